"""The top layer: the ``cplx-marl`` command line, paper-style figures and the studies.

Above every other layer (core <- envs <- baselines <- training <- studies): matplotlib and the
reports live here, so ``pip install cplx-marl`` without extras is a numpy/scipy control
library. Modules: :mod:`.cli` (the root parser; each command registers its own sub-parser),
:mod:`.simulate_cmd` (``simulate``), :mod:`.plotting` (figures of a trajectory),
:mod:`.compare_laws` and :mod:`.compare_laws_report` (``compare-laws``: complex vs
real-Laplacian followers, the study and its report),
:mod:`.orientation_drift` (``orientation``: the plane-switching drift table),
:mod:`.paths` (output paths checked before the work starts).
"""
