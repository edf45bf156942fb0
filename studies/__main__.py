"""``python -m cplx_marl.studies`` is the ``cplx-marl`` command."""

from .cli import main

raise SystemExit(main())
