r"""The ``cplx-marl compare-laws`` report: tables, plots and the verdicts of the study.

The study itself (formations, methods, simulation, metrics) is :mod:`.compare_laws`; this
module runs it, writes ``DIR/report.md`` and the PNG plots, and registers the command.
Matplotlib is imported lazily (Agg) inside the plotting functions.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from cplx_marl.affine.laws import BANDWIDTH, config_scale
from cplx_marl.formation import AxisFormation, Formation
from cplx_marl.training.arguments import output_dir

from .compare_laws import (
    SETTLE_TOL,
    Built,
    build,
    cases,
    counts,
    maneuver_for,
    methods,
    noise_study,
    shape_study,
    simulate,
    static_metrics,
    tracking_metrics,
)


# ============================================================================ plots
def _plot_tracking(
    path: Path, curves: dict[str, tuple[np.ndarray, np.ndarray]], title: str
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, (t, e) in curves.items():
        ax.semilogy(t, np.maximum(e, 1e-12), label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max follower error / R")
    ax.set_title(title)
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_noise(path: Path, sigmas: list[float], res: dict[str, list[float]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, vals in res.items():
        ax.loglog(sigmas, vals, "o-", label=name)
    ax.set_xlabel("measurement noise std / R")
    ax.set_ylabel("steady RMS follower error / R")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_shapes(path: Path, sh: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = sh["collinear"]
    fig, ax = plt.subplots(figsize=(6, 4))
    L = c["leaders"]
    ax.plot(L[:, 0], L[:, 1], "ks", ms=9, label="leaders (collinear)")
    ax.plot(*c["complex_followers"].T, "ro", label="complex Laplacian followers")
    ax.plot(*c["barycentric_followers"].T, "b^", label="barycentric followers")
    ax.plot(*c["stress_followers"].T, "gx", ms=9, label="stress followers")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_aspect("equal")
    ax.legend(fontsize=7)
    ax.set_title("paper formation, leaders moved onto a line")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ============================================================================ report
def _fmt(x: float) -> str:
    if isinstance(x, str):
        return x
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if math.isinf(x):
        return "not settled"
    if x == 0:
        return "0"
    if abs(x) >= 1e3 or abs(x) < 1e-3:
        return f"{x:.2e}"
    return f"{x:.3g}"


def _table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += [
        "| " + " | ".join(_fmt(x) if not isinstance(x, str) else x for x in r) + " |" for r in rows
    ]
    return "\n".join(lines)


def run(out: Path, quick: bool = False) -> Path:
    """Run the study and write ``out/report.md`` and PNG plots; returns the report path."""
    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    dt = 0.02 if quick else 0.01
    T = 10.0
    cs = cases(quick)
    built = [build(c) for c in cs]
    results: dict = {"track": {}, "rates": {}, "amp": {}, "noise": {}}
    md: list[str] = [
        "# compare-laws: complex Laplacian vs barycentric and stress-matrix followers",
        "",
        f"Command: `cplx-marl compare-laws --out {out}{' --quick' if quick else ''}` "
        f"(dt = {dt} s, T = {T} s). Each method runs on its own minimal graph "
        "(`cplx_marl.affine.graphs`). Feed-forward laws (complex ff1, barycentric "
        "feedforward, Zhao with neighbour velocities) use k = 2; relative-position laws "
        f"(complex ff3, barycentric relative, Zhao without velocities) are normalised to "
        f"the same bandwidth B = {BANDWIDTH} 1/s (fastest linear mode). Errors are "
        "relative to the formation size R (largest distance from the centroid).",
        "",
    ]

    # ---- edges and messages
    md += [
        "## Edges and messages per step",
        "",
        "links = directed sensing links (follower i measures p_j - p_i); messages = "
        "vectors received per step (ff1/feed-forward: neighbour velocities; ff3: the "
        "gamma messages of followers that read a follower; relative laws: none). Stress: "
        "undirected edges in total (of which leader-leader) and the dimension of the "
        "equilibrium-stress space.",
        "",
    ]
    rows = []
    for b in built:
        c = counts(b)
        cc, bb, ss = c.get("complex"), c.get("barycentric"), c.get("stress")
        rows.append(
            [
                b.case.name,
                str(b.case.n),
                str(b.case.n_leaders),
                f"{cc['links']} / {cc['ff1']} / {cc['ff3']}" if cc else "rejected",
                f"{bb['links']} / {bb['feedforward']} / 0" if bb else "rejected",
                (
                    f"{ss['links']} / {ss['feedforward']} / 0 ({ss['edges']} edges, "
                    f"{ss['leader_edges']} leader-leader, stress dim {ss['stress_dim']})"
                )
                if ss
                else "rejected",
            ]
        )
    md += [
        _table(
            [
                "formation",
                "n",
                "m",
                "complex links / ff1 msgs / ff3 msgs",
                "barycentric links / ff msgs / rel msgs",
                "stress links / ff msgs / rel msgs",
            ],
            rows,
        ),
        "",
    ]

    # ---- rejections
    md += ["## Which configurations each method rejects, and why", ""]
    rows = []
    for b in built:
        for fam in ("complex", "barycentric", "stress"):
            rows.append(
                [
                    b.case.name,
                    b.case.note,
                    fam,
                    "accepted" if fam not in b.errors else "`" + b.errors[fam] + "`",
                ]
            )
    md += [_table(["formation", "what", "method", "result"], rows), ""]

    # ---- tracking
    md += [
        "## Tracking over the paper-like maneuver",
        "",
        "Translation by 4R (3-D: and R in z) 0-6 s, rotation 60 deg 2-6 s, scale 0.5 4-5 s; "
        "leaders by eq. (vi2) from offsets N(0, (0.15 R)^2). rms = RMS follower distance "
        "to p*(t) over [0, 10] s; max[2,6] = largest follower error while the formation "
        f"rotates; settle = time after which every follower stays within {SETTLE_TOL} R.",
        "",
    ]
    rows = []
    curves_paper: dict = {}
    run_times: dict[str, float] = {}
    for b in built:
        man = maneuver_for(b.case)
        R = config_scale(b.case.nominal)
        rng = np.random.default_rng(7)
        p0 = man(0.0)[0] + 0.15 * R * rng.normal(size=b.case.nominal.shape)
        for meth in methods(b, man):
            t0 = time.perf_counter()
            traj = simulate(meth, man, p0, dt, T)
            run_times[f"{b.case.name} {meth.name}"] = time.perf_counter() - t0
            tm = tracking_metrics(meth, man, traj, dt, R)
            pstat = p0.copy()
            pstat[: meth.m] = b.case.nominal[: meth.m]
            pstat[meth.m :] = b.case.nominal[meth.m :] + 0.15 * R * rng.normal(
                size=(b.case.n - meth.m, b.case.d)
            )
            sm = static_metrics(meth, simulate(meth, man, pstat, dt, T, static=True), dt)
            rows.append(
                [
                    b.case.name,
                    meth.name,
                    tm["rms"],
                    tm["max_2_6"],
                    tm["settle"],
                    tm["final"],
                    sm["peak"],
                    sm["t1pct"],
                ]
            )
            results["track"][(b.case.name, meth.name)] = tm | sm
            if b.case.name == "paper-2d":
                t = np.arange(traj.shape[0]) * dt
                tgt = np.stack([man(tt)[0] for tt in t])
                e = np.linalg.norm(traj[:, meth.m :] - tgt[:, meth.m :], axis=-1).max(axis=1)
                curves_paper[meth.name] = (t, e / R)
    md += [
        _table(
            [
                "formation",
                "law",
                "rms / R",
                "max[2,6] / R",
                "settle [s]",
                "final / R",
                "static: peak |e_F|/|e_F(0)|",
                "static: time to 1 % [s]",
            ],
            rows,
        ),
        "",
    ]
    md += ["![tracking error, paper formation](tracking_paper_2d.png)", ""]
    _plot_tracking(
        out / "tracking_paper_2d.png", curves_paper, "paper formation: max follower error / R"
    )

    # ---- linear-mode analysis
    md += [
        "## Linear modes at equal bandwidth (relative-position laws)",
        "",
        f"Slowest decay rate when the fastest mode is B = {BANDWIDTH}: complex ff3 linear "
        "part B / cond(D_ff) (D_ff = W_ff^H W_ff, so cond(D_ff) = cond(W_ff)^2); stress "
        "B / cond(Omega_ff); barycentric B min Re(eig) / rho(I - A_ff). |X|_inf = largest "
        "row sum of |L_ff^{-1} L_fl| (leader-error amplification of the feed-forward "
        "laws; complex: max over channels).",
        "",
    ]
    rows = []
    for b in built:
        row = [b.case.name]
        if b.complex_nb is not None:
            q = b.case.nominal
            chans = [Formation(q[:, 0] + 1j * q[:, 1], b.complex_nb, b.case.n_leaders)]
            if b.case.d == 3:
                chans.append(AxisFormation(q[:, 2], b.complex_nb, b.case.n_leaders))
            rate = min(BANDWIDTH * F.D_ff_eigenvalues[0] / F.D_ff_eigenvalues[-1] for F in chans)
            amp = max(float(np.max(np.sum(np.abs(F.follower_map), axis=1))) for F in chans)
            row += [rate, amp]
        else:
            row += ["-", "-"]
        if b.bary is not None:
            ev = b.bary.L_ff_eigenvalues
            row += [
                BANDWIDTH * ev[0].real / np.max(np.abs(ev)),
                float(np.max(np.sum(np.abs(b.bary.follower_map), axis=1))),
            ]
        else:
            row += ["-", "-"]
        if b.stress is not None:
            w = np.linalg.eigvalsh(b.stress.L_ff)
            row += [
                BANDWIDTH * w[0] / w[-1],
                float(np.max(np.sum(np.abs(b.stress.follower_map), axis=1))),
            ]
        else:
            row += ["-", "-"]
        rows.append(row)
        results["rates"][b.case.name] = row[1::2]
        results["amp"][b.case.name] = row[2::2]
    md += [
        _table(
            [
                "formation",
                "complex ff3 rate",
                "complex |X|_inf",
                "barycentric rate",
                "barycentric |X|_inf",
                "stress rate",
                "stress |X|_inf",
            ],
            rows,
        ),
        "",
    ]

    # ---- shapes
    sh = shape_study()
    _plot_shapes(out / "shapes_collinear_leaders.png", sh)
    md += [
        "## Shapes reachable by moving the leaders only",
        "",
        "On the paper's nominal formation (all three methods accept it): (a) the leaders "
        "are moved onto the x axis; the table gives the largest distance of a follower "
        "from that line. With real weights each coordinate is constrained separately and "
        "rows sum to zero, so y_L = 0 forces y_F = 0: the affine methods provably keep the "
        "followers on the leaders' line; the complex Laplacian does not. (b) the "
        "leaders are moved by a shear x -> A x (A = [[1, 0.8], [0, 0.5]]), an affine map "
        "that is not a similarity; the table gives the distance of the followers from the "
        "sheared nominal / R: the affine methods follow exactly, the complex Laplacian "
        "cannot (its reachable shapes are complex-linear in the leaders). (c) real "
        "dimension of the reachable follower configurations (2 rank X).",
        "",
    ]
    rows = [
        [
            "(a) followers off the leaders' line",
            sh["collinear"]["complex"],
            sh["collinear"]["barycentric"],
            sh["collinear"]["stress"],
        ],
        [
            "(b) distance to the sheared nominal / R",
            sh["shear"]["complex"],
            sh["shear"]["barycentric"],
            sh["shear"]["stress"],
        ],
        [
            "(c) dimension of reachable follower configurations",
            str(sh["dims"]["complex"]),
            str(sh["dims"]["barycentric"]),
            str(sh["dims"]["stress"]),
        ],
        [
            "xi = max |X_ij|",
            sh["dims"]["xi_complex"],
            sh["dims"]["xi_barycentric"],
            sh["dims"]["xi_stress"],
        ],
    ]
    md += [
        _table(["", "complex", "barycentric", "stress"], rows),
        "",
        "![collinear leaders](shapes_collinear_leaders.png)",
        "",
    ]

    # ---- noise
    sigmas = [0.003, 0.01, 0.03] if quick else [0.001, 0.003, 0.01, 0.03, 0.1]
    Tn = 6.0 if quick else 20.0
    md += [
        "## Sensitivity to measurement noise",
        "",
        "Leaders hold the nominal; every follower's relative-position measurements "
        "p_j - p_i carry i.i.d. Gaussian noise of std sigma per coordinate, drawn afresh "
        f"every step (dt = {dt} s) and held over the step (exact steps for this "
        f"zero-order hold; ff3 by its backward-Euler step). Steady RMS follower error / R "
        f"over the second half of {Tn} s.",
        "",
    ]
    for b in built:
        if not b.case.noise:
            continue
        res = noise_study(b, maneuver_for(b.case), sigmas, dt, Tn)
        results["noise"][b.case.name] = {k: v[-1] / sigmas[-1] for k, v in res.items()}
        rows = [[name] + vals + [vals[-1] / sigmas[-1]] for name, vals in res.items()]
        md += [
            f"### {b.case.name}",
            "",
            _table(
                ["law"]
                + [f"sigma = {s} R" for s in sigmas]
                + ["gain (error / sigma, largest sigma)"],
                rows,
            ),
            "",
        ]
        fname = f"noise_{b.case.name.replace('-', '_')}.png"
        _plot_noise(out / fname, sigmas, res)
        md += [f"![noise]({fname})", ""]

    md += [
        "## Where the complex Laplacian loses (measured above)",
        "",
        *_losses(results, sh, built),
        "",
    ]
    md += ["## Where it wins (measured above)", "", *_wins(results, sh, built), ""]
    md += [f"Total run time {time.perf_counter() - t_start:.1f} s.", ""]
    path = out / "report.md"
    path.write_text("\n".join(md))
    return path


def _num(x) -> float:
    return float(x) if not isinstance(x, str) else math.nan


def _losses(res: dict, sh: dict, built: list[Built]) -> list[str]:
    """Plain statements computed from the measurements above."""
    out = [
        f"- Shear / non-uniform scaling (paper formation): the affine methods follow a shear "
        f"of the leaders exactly ({_fmt(sh['shear']['stress'])} R), the complex Laplacian "
        f"leaves its followers {_fmt(sh['shear']['complex'])} R from the sheared shape: its "
        "reachable shapes are complex-linear in the leaders, so it cannot scale the axes "
        "independently or shear."
    ]
    if sh["dims"]["complex"] < sh["dims"]["barycentric"]:
        out.append(
            f"- On the paper's own graph the complex followers reach a "
            f"{sh['dims']['complex']}-dimensional set of configurations by moving the leaders, "
            f"the affine methods {sh['dims']['barycentric']} (rank W_fl = 2: follower 5 reads "
            "no leader, docs/paper-notes.md#shape-rank)."
        )
    slow = []
    for name, (c, bb, ss) in res["rates"].items():
        c, bb, ss = _num(c), _num(bb), _num(ss)
        if not math.isnan(c) and not math.isnan(ss) and c < min(bb, ss):
            slow.append(f"{name}: {_fmt(c)} vs stress {_fmt(ss)}, barycentric {_fmt(bb)}")
    if slow:
        out.append(
            "- Slower linear decay of the relative-position law at equal bandwidth "
            "(ff3's linear part decays at B / cond(W_ff)^2; per second): "
            + "; ".join(slow)
            + ". Only the sliding term alpha_2 F(zeta) makes ff3 fast."
        )
    for name, gains in res["noise"].items():
        ff3 = gains.get("complex ff3", math.nan)
        best_rel = min(
            gains.get("barycentric relative", math.inf), gains.get("stress relative", math.inf)
        )
        if ff3 > best_rel:
            out.append(
                f"- Noise ({name}): ff3's error/sigma gain is {_fmt(ff3)} against "
                f"{_fmt(best_rel)} for the best real-Laplacian relative law (the "
                "sliding term alpha_2 F(zeta) responds to noise on zeta at full "
                "speed alpha_2, a likely cause; not isolated here)."
            )
        ff1 = gains.get("complex ff1", math.nan)
        best_ff = min(
            gains.get("barycentric feedforward", math.inf),
            gains.get("stress feedforward", math.inf),
        )
        if ff1 > best_ff:
            out.append(f"- Noise ({name}): ff1 gain {_fmt(ff1)} vs {_fmt(best_ff)}.")
    amp = [
        f"{name}: {_fmt(_num(a[0]))} vs {_fmt(_num(a[1]))}"
        for name, a in res["amp"].items()
        if not math.isnan(_num(a[0]))
        and not math.isnan(_num(a[1]))
        and _num(a[0]) > min(_num(a[1]), _num(a[2]))
    ]
    if amp:
        out.append(
            "- Larger leader-error amplification |X|_inf (complex vs barycentric): "
            + "; ".join(amp)
            + "."
        )
    worse = []
    for b in built:
        n = b.case.name
        cm = [v["rms"] for (c, m_), v in res["track"].items() if c == n and "complex" in m_]
        am = [v["rms"] for (c, m_), v in res["track"].items() if c == n and "complex" not in m_]
        if cm and am and min(cm) > min(am):
            worse.append(f"{n}: {_fmt(min(cm))} vs {_fmt(min(am))}")
    if worse:
        out.append("- Higher best-law tracking RMS error / R: " + "; ".join(worse) + ".")
    out.append(
        "- Communication: ff3 needs messages (gamma) from the followers that read a "
        "follower; the barycentric and stress laws without velocities need none, only "
        "sensing (at the price of more links)."
    )
    return out


def _wins(res: dict, sh: dict, built: list[Built]) -> list[str]:
    out = [
        f"- Collinear leaders: the complex followers stay up to "
        f"{_fmt(sh['collinear']['complex'])} off the leaders' line; the affine methods "
        f"keep them on it ({_fmt(sh['collinear']['stress'])}), provably."
    ]
    rej = [
        b.case.name
        for b in built
        if "complex" not in b.errors and ("stress" in b.errors or "barycentric" in b.errors)
    ]
    if rej:
        out.append("- Accepted by the complex Laplacian only: " + ", ".join(rej) + ".")
    fewer = [
        f"{b.case.name} ({counts(b)['complex']['links']} vs "
        f"{counts(b)['barycentric']['links']} / {counts(b)['stress']['links']})"
        for b in built
        if b.complex_nb is not None and b.bary is not None and b.stress is not None
    ]
    if fewer:
        out.append(
            "- Fewer sensing links (complex vs barycentric / stress): " + "; ".join(fewer) + "."
        )
    better = []
    for b in built:
        n = b.case.name
        cm = [v["rms"] for (c, m_), v in res["track"].items() if c == n and "complex" in m_]
        am = [v["rms"] for (c, m_), v in res["track"].items() if c == n and "complex" not in m_]
        if cm and am and min(cm) <= min(am):
            better.append(f"{n}: {_fmt(min(cm))} vs {_fmt(min(am))}")
    if better:
        out.append(
            "- Lower or equal best-law tracking RMS error / R: "
            + "; ".join(better)
            + ". ff3 tracks moving leaders exactly once sliding, where Zhao's law "
            "without velocities keeps a bounded error."
        )
    out.append(
        "- With m = d + 1 leaders both affine methods have the same map X (the unique "
        "affine map fixed by the leaders), so their feed-forward laws give identical "
        "trajectories; the comparison is then complex vs affine."
    )
    return out


def register(sub) -> argparse.ArgumentParser:
    """Add the ``compare-laws`` sub-command to ``sub`` (an argparse sub-parser action)."""
    ap = sub.add_parser(
        "compare-laws",
        help="complex vs real-Laplacian (barycentric, stress) "
        "followers: report with tables and plots",
        description=(
            "cplx-marl compare-laws: the complex Laplacian beside the real-Laplacian baselines."
        ),
    )
    ap.add_argument("--out", default="results/compare-laws", help="output directory")
    ap.add_argument("--quick", action="store_true", help="small formations, coarse dt (< 60 s)")
    ap.set_defaults(func=command)
    return ap


def command(args: argparse.Namespace) -> int:
    """``cplx-marl compare-laws --out DIR [--quick]``: returns the exit code."""
    out = output_dir(args.out, "--out")  # before the study, not after it
    path = run(out, quick=args.quick)
    print(f"wrote {path}")
    return 0
