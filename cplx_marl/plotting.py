"""Moved out of the core: ``cplx_marl.plotting`` is now ``cplx_marl.studies.plotting``.

The core (``cplx_marl/``) imports only numpy and scipy, so what draws figures, writes
reports or parses the command line lives in the top layer, ``cplx_marl.studies`` (install the
``[plot]`` extra for matplotlib). This stub only says where it went (README, "Layout").
"""

raise ImportError("cplx_marl.plotting moved to cplx_marl.studies.plotting (README, 'Layout')")
