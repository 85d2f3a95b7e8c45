"""`python -m smd_handcap ...` from the repository root: see cli.py."""
import os
import sys

# One BLAS thread unless told otherwise: the tracker's products are small (81x64), threads
# only spin on them, and a pipeline runs one take per core. Set before NumPy is first
# imported; an explicit setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from .cli import main  # noqa: E402

sys.exit(main())
