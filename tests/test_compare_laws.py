"""The compare-laws study: the quick run writes the report with every section."""

from __future__ import annotations

import numpy as np

from cplx_marl import Formation
from cplx_marl.studies.cli import main as cli_main
from cplx_marl.studies.compare_laws import PAPER_GRAPH, PAPER_R, AffineManeuver


def test_affine_maneuver_matches_core_maneuver():
    r2 = np.column_stack([PAPER_R.real, PAPER_R.imag])
    man = AffineManeuver(r2, np.array([20.0, 0.0]))
    core = man.complex_maneuver(Formation(PAPER_R, PAPER_GRAPH, 3))
    for t in (0.0, 1.3, 3.7, 4.5, 5.9, 8.0):
        p, v = man(t)
        z, dz = core.targets(t)
        np.testing.assert_allclose(p[:, 0] + 1j * p[:, 1], z, atol=1e-12)
        np.testing.assert_allclose(v[:, 0] + 1j * v[:, 1], dz, atol=1e-12)


def test_quick_report(tmp_path):
    assert cli_main(["compare-laws", "--out", str(tmp_path), "--quick"]) == 0
    text = (tmp_path / "report.md").read_text()
    for section in (
        "## Edges and messages per step",
        "## Which configurations each method rejects, and why",
        "## Tracking over the paper-like maneuver",
        "## Linear modes at equal bandwidth",
        "## Shapes reachable by moving the leaders only",
        "## Sensitivity to measurement noise",
        "## Where the complex Laplacian loses (measured above)",
        "## Where it wins (measured above)",
    ):
        assert section in text, section
    for png in ("tracking_paper_2d.png", "shapes_collinear_leaders.png", "noise_paper_2d.png"):
        assert (tmp_path / png).stat().st_size > 1000
    assert "lie off the leaders' line" in text  # a rejection message is reported
    assert "| paper-2d | complex ff1 |" in text
