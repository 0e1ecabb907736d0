"""Name -> class registries, so that a new leader or embedding plugs in from one file."""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

from fwflock.config import ConfigError

T = TypeVar("T")


class Registry(dict[str, type[T]], Generic[T]):
    """A dict of registered classes with a decorator to add one and a lookup that explains misses.

    Args:
        kind: what is registered, for error messages ("leader", "embedding").
    """

    def __init__(self, kind: str) -> None:
        super().__init__()
        self.kind = kind

    def register(self, name: str) -> Callable[[type[T]], type[T]]:
        """Class decorator that makes a class available under ``name``."""

        def deco(cls: type[T]) -> type[T]:
            if name in self:
                raise ValueError(f"{self.kind} {name!r} is already registered")
            self[name] = cls
            return cls

        return deco

    def lookup(self, name: str, field: str) -> type[T]:
        """The class registered as ``name``.

        Raises:
            ConfigError: naming ``field`` (the setting the user gave) and the accepted names.
        """
        if name not in self:
            raise ConfigError(f"{field} must be one of {sorted(self)} (got {name!r})")
        return self[name]
