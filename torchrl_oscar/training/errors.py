"""The error every bad config value raises (standard library only, so every module can)."""

from __future__ import annotations

__all__ = ["ConfigError"]


class ConfigError(ValueError):
    """A config value that cannot run: the message names the key, the value and the rule."""
