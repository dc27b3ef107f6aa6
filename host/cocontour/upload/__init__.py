"""`cocontour upload`: streaming a plan to the nodes, watching them, recording
the run; and starting the two firmware nodes (nodes). Importing this package
imports no CAN stack: options are read by the CLI without it."""
