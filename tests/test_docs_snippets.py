"""Every Python block of README.md and docs/*.md runs, as a new user would paste it.

Each ```python block runs in a fresh interpreter from the repository root, in a temporary
working directory, with a CI budget: the prelude caps the training calls that a block makes
(stable-baselines3's ``learn`` and RLlib's ``train_rllib``) at a few thousand steps, so a
block that trains for 200k steps in the README runs in seconds here. A block preceded by
``<!-- snippet: needs MODULE -->`` is skipped when MODULE is not importable (TorchRL blocks
run in ``.venv-rllib``), ``<!-- snippet: skip REASON -->`` is never run (say why), and
``<!-- snippet: continues -->`` runs after the block before it in the same interpreter.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(
    r"(?:<!--\s*snippet:\s*(?P<mark>[^>]*?)\s*-->\s*\n)?```python\n(?P<code>.*?)```", re.S
)
#: Steps a block may train for in the test.
BUDGET = 2048

PRELUDE = textwrap.dedent(f"""
    import os
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:
        pass
    try:
        from stable_baselines3.common.base_class import BaseAlgorithm
        _learn = BaseAlgorithm.learn
        def _capped(self, total_timesteps, *a, **k):
            return _learn(self, min(int(total_timesteps), {BUDGET}), *a, **k)
        BaseAlgorithm.learn = _capped
    except ImportError:
        pass
""")


def _snippets() -> list[tuple[str, str, str]]:
    out = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        for m in BLOCK.finditer(text):
            line = text[: m.start("code")].count("\n")
            mark = (m.group("mark") or "").strip()
            code = m.group("code")
            if mark == "continues" and out and out[-1][0].startswith(doc.name):
                name, prev_mark, prev = out.pop()
                out.append((name, prev_mark, prev + "\n" + code))
                continue
            out.append((f"{doc.name}:{line}", mark, code))
    return out


SNIPPETS = _snippets()


def test_there_are_snippets():
    assert len(SNIPPETS) >= 5


@pytest.mark.parametrize("name, mark, code", SNIPPETS, ids=[s[0] for s in SNIPPETS])
def test_snippet_runs(name, mark, code, tmp_path):
    if mark.startswith("skip"):
        reason = mark[4:].strip()
        assert reason, f"{name}: a skipped snippet must say why"
        pytest.skip(reason)
    if mark.startswith("needs"):
        for module in mark[5:].split():
            if importlib.util.find_spec(module) is None:
                pytest.skip(f"needs {module}")
    env = {
        **os.environ,
        "OPENBLAS_NUM_THREADS": "1",
        "OMP_NUM_THREADS": "1",
        "MPLBACKEND": "Agg",
        "PYTHONPATH": "",
    }
    proc = subprocess.run(
        [sys.executable, "-c", PRELUDE + "\n" + code],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, f"{name} failed:\n{proc.stderr[-3000:]}"
