"""The ``kw_sim_node`` console script: SIGINT while the node's modules (the walker's compiled
kernels among them) load ends the process with exit code 0 (:mod:`kw_contract.startup`)."""
from kw_contract.startup import run_main


def main() -> int:
    """Load :mod:`kw_sim_node.sim_node` and run its ``main``."""
    return run_main("kw_sim_node.sim_node")
