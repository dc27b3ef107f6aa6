"""cocontour's benchmarks: `python -m bench [--quick] [planner|fastest|stream|firmware]`.

- planner   the paper's tree search: wall time of the paper's case, growth with length
- fastest   the fastest traversal within the joint limits: cooperative, mono, TOPP-RA mono
- stream    the plan over vcan to both firmware nodes: lockstep rate, real-time jitter, bus load
- firmware  instructions per cycle (callgrind) and heap allocations of the node

See bench/__main__.py for how the bus parts find (or boot) a vcan bus.
Benchmark-only dependencies are in bench/requirements.txt (toppra).
"""
