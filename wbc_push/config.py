"""Reading and validating the project's TOML data files (robots/*.toml, tasks/*.toml).

Every error names the file, the dotted key and what was expected, so a wrong file is fixed in one look.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent


class ConfigError(ValueError):
    """A robot or task file is missing a key, has a wrong type or an out-of-range value."""

    def __init__(self, path: Path | str, key: str, expected: str, got: Any = None) -> None:
        self.path, self.key, self.expected = str(path), key, expected
        got_text = "" if got is None else f" (got {got!r})"
        super().__init__(f"{path}: key '{key}': expected {expected}{got_text}")


def load_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; a syntax error becomes a ConfigError naming the file."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError as exc:
        raise ConfigError(path, "<file>", "an existing TOML file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "<file>", f"valid TOML ({exc})") from exc


def resolve_data_file(kind: str, name_or_path: str) -> Path:
    """Find `robots/<name>.toml` or `tasks/<name>.toml`, or take an explicit path to a .toml file."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml":
        if not candidate.is_file():
            raise ConfigError(candidate, "<file>", f"an existing {kind} file")
        return candidate
    folder = REPO_ROOT / kind
    path = folder / f"{name_or_path}.toml"
    if not path.is_file():
        allowed = sorted(p.stem for p in folder.glob("*.toml"))
        raise ConfigError(path, "<file>", f"one of {allowed} or a path to a .toml file", name_or_path)
    return path


class Section:
    """Typed access to one table of a TOML file, with errors naming file and dotted key."""

    def __init__(self, path: Path, data: dict[str, Any], prefix: str = "") -> None:
        self.path, self.data, self.prefix = path, data, prefix

    def _key(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def has(self, key: str) -> bool:
        return key in self.data

    def section(self, key: str) -> Section:
        value = self.data.get(key)
        if not isinstance(value, dict):
            raise ConfigError(self.path, self._key(key), "a table", value)
        return Section(self.path, value, self._key(key))

    def keys(self) -> list[str]:
        return list(self.data.keys())

    def raw(self, key: str) -> Any:
        if key not in self.data:
            raise ConfigError(self.path, self._key(key), "a value (key is missing)")
        return self.data[key]

    def string(self, key: str, allowed: Sequence[str] | None = None) -> str:
        value = self.raw(key)
        if not isinstance(value, str):
            raise ConfigError(self.path, self._key(key), "a string", value)
        if allowed is not None and value not in allowed:
            raise ConfigError(self.path, self._key(key), f"one of {list(allowed)}", value)
        return value

    def boolean(self, key: str) -> bool:
        value = self.raw(key)
        if not isinstance(value, bool):
            raise ConfigError(self.path, self._key(key), "true or false", value)
        return value

    def number(self, key: str, low: float | None = None, high: float | None = None,
               default: float | None = None) -> float:
        if key not in self.data and default is not None:
            return float(default)
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
            raise ConfigError(self.path, self._key(key), "a finite number", value)
        if (low is not None and value < low) or (high is not None and value > high):
            raise ConfigError(self.path, self._key(key), f"a number in [{low}, {high}]", value)
        return float(value)

    def array(self, key: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        value = self.raw(key)
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigError(self.path, self._key(key), "an array of numbers", value) from exc
        if shape is not None and arr.shape != shape:
            raise ConfigError(self.path, self._key(key), f"an array of shape {shape}", f"shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ConfigError(self.path, self._key(key), "finite numbers", value)
        return arr

    def strings(self, key: str) -> list[str]:
        value = self.raw(key)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(self.path, self._key(key), "a list of strings", value)
        return list(value)
