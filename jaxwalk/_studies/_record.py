"""The one style of the studies' results: a dataclass whose fields are also its keys.

Every study returns a [`Record`][]: its fields are read as attributes
(`result.step_up`) or as keys (`result["step_up"]`, `dict(result)`, `**result`),
so a result reads the same as the JSON file the command line writes of it
(`json.load` of that file gives a dict with the same keys), and the functions that
take a result (the plots, the tables) take either. Fields that hold rows (a
branch's points, a sweep's values, a report's energy shares) are plain dicts and
lists, as in the file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import Any


class Record(Mapping):
    """Base of the studies' result dataclasses: a read-only mapping of the fields."""

    def __getitem__(self, key: str) -> Any:
        if not isinstance(key, str) or key not in self._names():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())

    def _names(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self))

    def to_dict(self) -> dict:
        """The fields as a plain dict (the JSON document of the result; rows are
        shared, not copied)."""
        return {k: getattr(self, k) for k in self._names()}
