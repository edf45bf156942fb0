"""``cplx-marl benchmarl``: the parser needs no BenchMARL; without it the command exits 2."""

from __future__ import annotations

import sys

from cplx_marl.studies import benchmarl_cmd, cli


def test_parser_builds_without_benchmarl(monkeypatch):
    monkeypatch.setitem(sys.modules, "benchmarl", None)
    args = cli.build_parser().parse_args(
        ["benchmarl", "--algorithm", "masac", "--task", "passage_commander", "--frames", "100"]
    )
    assert (args.algorithm, args.task, args.frames) == ("masac", "passage_commander", 100)
    assert args.func is benchmarl_cmd.command


def test_without_benchmarl_the_command_names_the_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "cplx_marl.envs.benchmarl", None)
    assert cli.main(["benchmarl", "--frames", "10"]) == 2
    assert "[benchmarl]" in capsys.readouterr().err
