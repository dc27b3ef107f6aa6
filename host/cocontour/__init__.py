"""cocontour: cooperative contour control of two planar 2-link robots.

Modules, one concept each:
  errors      the exception tree (the CLI turns these into `error: ...`)
  cell        the two-robot cell (TOML) and its defaults
  kinematics  forward and inverse kinematics (eqs. 4, 5, 12, 14)
  contour     contours parameterised by arc length, and distance to them
  contour_files  contours from CSV, DXF and SVG files (ezdxf, svgelements, scipy: lazily)
  profile     the trapezoidal cooperative speed profile (eqs. 1, 2)
  planner     the paper's tree search (eqs. 9-15) and the mono baseline
  balanced    a split of the relative motion that minimises peak accelerations
  fastest     the shortest traversal by searching the trapezoid; the independent stream check
  topp        the time-optimal speed profile for the pair, on a split chosen for time
  collision   capsule clearance between the two arms
  servo       the discrete servo model of eq. (8)
  compensate  setpoints whose servo response is the plan (servo-lag compensation)
  metrics     contour error, peaks, H
  planio      plan and run files (CSV + JSON metadata), written atomically
  report      figures and summaries (matplotlib, imported lazily)
  proto       frame encoding and decoding from proto/cocontour.dbc
  bus         the only module that talks to python-can
  upload      streaming a plan to the nodes and collecting feedback
  nodes       starting and stopping the two firmware nodes
  cli         the `cocontour` command
"""

__version__ = "0.1.0"
