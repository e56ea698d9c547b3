"""Session-owning agents that wire the blocs together."""
from agents.reinforce import ReinforceAgent

__all__ = ["ReinforceAgent"]
