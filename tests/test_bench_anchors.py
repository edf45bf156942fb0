"""``cplx-marl bench``: anchor discovery and the missing-anchor error (no bench is run)."""

from __future__ import annotations

import sys
import types

import pytest

from cplx_marl.training import bench


def _fake_mpe2(tmp_path, monkeypatch, modules):
    pkg = tmp_path / "mpe2"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for name in modules:
        (pkg / f"{name}.py").write_text("")
    fake = types.ModuleType("mpe2")
    fake.__path__ = [str(pkg)]
    monkeypatch.setitem(sys.modules, "mpe2", fake)


def test_highest_simple_spread_version_is_discovered(tmp_path, monkeypatch):
    _fake_mpe2(
        tmp_path,
        monkeypatch,
        [
            "simple_spread_v3",
            "simple_spread_v10",
            "simple_spread_v4",
            "simple_spread_v4_old",
            "simple_v3",
        ],
    )
    assert bench.mpe2_simple_spread() == "simple_spread_v10"


def test_installed_mpe2_and_versions():
    pytest.importorskip("mpe2")
    pytest.importorskip("vmas")
    pytest.importorskip("supersuit")
    name = bench.mpe2_simple_spread()
    assert name.startswith("simple_spread_v")
    __import__(f"mpe2.{name}")
    versions = bench.anchor_versions()
    assert list(versions) == ["mpe2", "vmas", "supersuit"]
    assert name in versions["mpe2"]
    assert all(v[0].isdigit() for v in versions.values())


def test_mpe2_without_simple_spread_is_an_error(tmp_path, monkeypatch):
    _fake_mpe2(tmp_path, monkeypatch, ["simple_tag_v4"])
    with pytest.raises(bench.AnchorError, match="no simple_spread_vN"):
        bench.mpe2_simple_spread()


@pytest.mark.parametrize("missing", bench.ANCHOR_PACKAGES)
def test_missing_anchor_exits_non_zero_before_the_run(missing, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, missing, None)  # import raises ImportError
    for var in bench.THREAD_VARS:  # no re-exec in a subprocess
        monkeypatch.setenv(var, "1")

    def no_bench(*args, **kwargs):
        raise AssertionError("a section ran although an anchor is missing")

    for fn in ("_ours_pettingzoo", "_engine", "_mpe", "_vmas", "_ppo"):
        monkeypatch.setattr(bench, fn, no_bench)
    assert bench.main(["--quick"]) == bench.EXIT_ANCHOR
    err = capsys.readouterr().err
    assert f"anchor {missing!r} cannot be imported" in err
    assert "[bench]" in err


def test_anchor_failing_during_measurement_is_named(monkeypatch):
    pytest.importorskip("vmas")

    def broken(*args, **kwargs):
        raise RuntimeError("scenario gone")

    monkeypatch.setattr(bench, "_vmas", broken)
    with pytest.raises(bench.AnchorError, match=r"'vmas' \(navigation, num_envs=1\).*gone"):
        bench._measure("'vmas' (navigation, num_envs=1)", lambda: bench._vmas(1, 0.1))


@pytest.mark.parametrize("missing", ["benchmarl", "vmas"])
def test_benchmarl_section_without_an_anchor_exits_non_zero(missing, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, missing, None)  # import raises ImportError
    for var in bench.THREAD_VARS:  # no re-exec in a subprocess
        monkeypatch.setenv(var, "1")
    monkeypatch.setattr(bench, "_measure", None)  # nothing is measured
    assert bench.main(["--benchmarl", "--quick"]) == bench.EXIT_ANCHOR
    err = capsys.readouterr().err
    # the first anchor that cannot be imported is named (benchmarl may be missing too)
    assert "cannot be imported" in err and "[benchmarl]" in err
    assert f"anchor {missing!r}" in err or "anchor 'benchmarl'" in err
