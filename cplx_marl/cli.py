"""Moved out of the core: ``cplx_marl.cli`` is now ``cplx_marl.studies.cli``.

The core (``cplx_marl/``) imports only numpy and scipy, so what draws figures, writes
reports or parses the command line lives in the top layer, ``cplx_marl.studies`` (install the
``[plot]`` extra for matplotlib). This stub only says where it went (README, "Layout").
"""

raise ImportError("cplx_marl.cli moved to cplx_marl.studies.cli (README, 'Layout')")
