"""The CAN link: the protocol from proto/cocontour.dbc, the bus (the only
place that talks to python-can) and the CiA 402 drive state machine."""
