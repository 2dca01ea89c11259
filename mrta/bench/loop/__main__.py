"""`python -m mrta.bench.loop allocator|agent ...`: the benchmark's instrumented nodes (nodes.py)."""

import sys

from mrta.bench.loop.nodes import agent_child, allocator_child

if len(sys.argv) > 1 and sys.argv[1] in ("allocator", "agent"):
    sys.exit((allocator_child if sys.argv[1] == "allocator" else agent_child)(sys.argv[2:]))
sys.exit("usage: mrta bench loop  (python -m mrta.bench.loop allocator|agent ... are its instrumented nodes)")
