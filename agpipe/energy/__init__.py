"""Energy model and SOC traces (pure functions): the names of :mod:`agpipe.energy.model`,
re-exported from its ``__all__`` (their one list)."""

from agpipe.energy import model
from agpipe.energy.model import *  # noqa: F403 (the names are model.__all__, listed once there)

__all__: list[str] = []
__all__ += model.__all__  # the form type checkers read as a re-export of model's names
