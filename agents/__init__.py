"""The agent (runs one REINFORCE graph in a Session) and the trainer (the epoch loop around it)."""
from agents.reinforce import ReinforceAgent
from agents.trainer import Trainer

__all__ = ["ReinforceAgent", "Trainer"]
