"""cocontour: cooperative contour control of two planar 2-link robots.

The layers, each a sub-package, each importing only those below it:

  core    <- plan, files, link <- upload, report <- cli

tests/test_layers.py walks the imports and holds this.
"""

import os

__version__ = "0.1.0"

# One BLAS thread unless the environment says otherwise (read when numpy is first imported):
# the planners' matrices are small, and OpenBLAS's thread pool costs about 35 ms of every
# command's start-up and made `plan --method balanced` slower, not faster (README, Performance).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
