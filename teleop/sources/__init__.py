"""Hand sources behind a registry: `make_source(name, **kwargs)`.

Importing this package registers every built-in source: leap-replay, leap-live, joints, synthetic (with the
`teleoperator` generator).
"""

from teleop.sources.base import Source, SourceError, available, make_source, register, source_class, sources  # isort: skip
from teleop.sources import joints, leap_live, leap_replay, synthetic, teleoperator  # noqa: F401, E402  (registration)

__all__ = ["Source", "SourceError", "available", "make_source", "register", "source_class", "sources"]
