"""``python -m vehicles``: one vehicle process."""

import os

# One BLAS thread per process: the model's matrices are tiny, and fifty vehicle processes
# must not each start (and spin) a thread pool per core. Set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402

from vehicles.cli import main  # noqa: E402

sys.exit(main())
