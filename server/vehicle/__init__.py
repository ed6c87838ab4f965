"""The vehicle side: ``covcon agent``, a virtual vehicle on Zenoh that follows the console's
commands or runs the distributed algorithm itself."""

from ._agent import AGENT_MODELS, CmdGate, VirtualAgent, fetch_scenario

__all__ = ["AGENT_MODELS", "CmdGate", "VirtualAgent", "fetch_scenario"]
