"""Moved to ``common.logs`` (rank-aware logging for the whole repository); kept as an alias."""

from common.logs import _rank, configure, get_logger

__all__ = ["_rank", "configure", "get_logger"]
