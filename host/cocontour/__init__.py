"""cocontour: cooperative contour control of two planar 2-link robots.

The layers, each a sub-package, each importing only those below it:

  core    <- plan, files, link <- upload, report <- cli

tests/test_layers.py walks the imports and holds this.
"""

__version__ = "0.1.0"
