"""A small registry of algorithms by name (the config's ``algorithm = "..."`` key)."""

from __future__ import annotations

from typing import TypeVar

from algorithms.base import Algorithm

_REGISTRY: dict[str, type[Algorithm]] = {}

T = TypeVar("T", bound=type[Algorithm])


def register(cls: T) -> T:
    """Class decorator: make ``cls`` reachable as ``get(cls.name)``."""
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"{cls.__qualname__} needs a non-empty class attribute 'name'")
    existing = _REGISTRY.get(name)
    if existing is not None and existing is not cls:
        raise ValueError(f"algorithm name {name!r} already registered by {existing.__qualname__}")
    _REGISTRY[name] = cls
    return cls


def get(name: str) -> type[Algorithm]:
    """The algorithm class registered as ``name``; a clear error lists the known names."""
    import algorithms  # noqa: F401  (importing the package registers every algorithm)

    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown algorithm {name!r}; known: {names()}") from None


def names() -> list[str]:
    """Registered algorithm names, sorted."""
    import algorithms  # noqa: F401

    return sorted(_REGISTRY)
