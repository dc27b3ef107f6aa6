"""The CAN link: the protocol from proto/cocontour.dbc, the port types the
host's logic talks through (port), the bus (the only place that talks to
python-can) and the CiA 402 drive state machine."""
