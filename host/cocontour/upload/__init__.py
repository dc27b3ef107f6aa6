"""`cocontour upload`: streaming a plan to the nodes, watching them, recording the run.

    options    the command's options and defaults (no CAN stack: the CLI reads them)
    stops      why a run stopped: the RunStopped errors and the EMCY meanings
    collector  every frame read during a run, by kind and cycle; the FAULT/boot-up checks
    watch      when each node was last heard of; waiting for, starting and stopping the nodes
    configure  each node's SDO configuration before the first SYNC (--pdo, Ts, heartbeats, CSP)
    plan_raws  the plan as upload keeps it: int32 raw positions read in blocks, the time grid
    setpoints  both nodes' setpoint bytes of every cycle, packed once
    stream     the lockstep and realtime stream loops, and their progress line
    record     the run file as it goes: final rows and the achieved metrics
    summary    bus loads, the summary stored in RUN.json, and its printout
    run        the command: its argument checks and run(args)
    nodes      starting and stopping the two firmware nodes (python -m cocontour.upload.nodes)

Importing this package imports nothing: only `run` and the modules it uses load
cantools, and python-can comes in when the bus is opened.
"""
