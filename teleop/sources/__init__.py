"""Hand sources behind a registry: `make_source(name, **kwargs)`."""

from teleop.sources.base import Source, SourceError, available, make_source, register

__all__ = ["Source", "SourceError", "available", "make_source", "register"]
