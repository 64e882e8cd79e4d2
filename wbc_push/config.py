"""Reading and validating the project's TOML data files: robot files and task files.

The robot and task files the package ships are package data (`wbc_push/robots/<name>.toml`,
`wbc_push/tasks/<name>.toml`), found by name through `importlib.resources`, so an installed package loads
them as a source checkout does; a user's own file is given by its path.

Every error names the file, the dotted key and what was expected, so a wrong file is fixed in one look.
A loader reads a file through `Section`s, which remember every key asked for; once the loader has built
its dataclasses, `check_known_keys` reports the first key in the file that nothing asked for (a typo, or a
setting that would otherwise do nothing without a word).
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

DATA_KINDS = ("robots", "tasks", "reality")
KIND_NAMES = {"robots": "robot", "tasks": "task", "reality": "reality profile"}   # one file of each kind


class ConfigError(ValueError):
    """A robot or task file is missing a key, has a wrong type, an out-of-range value or an unknown key."""

    def __init__(self, path: Path | str, key: str, expected: str, got: Any = None) -> None:
        self.path, self.key, self.expected = str(path), key, expected
        got_text = "" if got is None else f" (got {got!r})"
        super().__init__(f"{path}: key '{key}': expected {expected}{got_text}")


def load_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; a missing file or a syntax error becomes a ConfigError naming the file."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError as exc:
        raise ConfigError(path, "<file>", "an existing TOML file") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(path, "<file>", f"valid TOML in UTF-8 ({exc})") from exc
    except OSError as exc:      # a folder, no permission, a name too long
        raise ConfigError(path, "<file>", f"a readable TOML file ({exc.strerror or exc})") from exc


def is_file(path: Path) -> bool:
    """Whether `path` is a file; a name the system cannot even look up (too long) is not one."""
    try:
        return path.is_file()
    except OSError:
        return False


def data_dir(kind: str) -> Path:
    """The package's folder of shipped `kind` files ("robots", "tasks" or "reality": reality profiles).

    A wheel installs the package on the file system, so the resource folder is a real directory."""
    if kind not in DATA_KINDS:
        raise ValueError(f"unknown data file kind '{kind}'; expected one of {list(DATA_KINDS)}")
    return Path(str(resources.files("wbc_push") / kind))


def shipped_names(kind: str) -> list[str]:
    """Names of the `kind` files shipped with the package, sorted (`["g1"]` for "robots")."""
    folder = data_dir(kind)
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


def resolve_data_file(kind: str, name_or_path: str, relative_to: Path | None = None) -> Path:
    """The file behind a name or a path: a name without `.toml` is a shipped file of that kind
    (`wbc_push/<kind>/<name>.toml`); anything ending in `.toml` is a path, taken relative to `relative_to`
    when given and not absolute (a task file's `extends`), else as given (relative to the working folder)."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml":
        if relative_to is not None and not candidate.is_absolute():
            candidate = relative_to / candidate
        if not is_file(candidate):
            raise ConfigError(candidate, "<file>", f"an existing {KIND_NAMES.get(kind, kind)} file")
        return candidate
    path = data_dir(kind) / f"{name_or_path}.toml"
    if not is_file(path):
        raise ConfigError(path, "<file>", f"one of {shipped_names(kind)} or a path to a .toml file", name_or_path)
    return path


def key_sources(data: Mapping[str, Any], path: Path, prefix: str = "") -> dict[str, Path]:
    """Every dotted key of `data` (tables and values, at any depth) mapped to `path`, the file it is written in."""
    out: dict[str, Path] = {}
    for key, value in data.items():
        dotted = f"{prefix}.{key}" if prefix else key
        out[dotted] = path
        if isinstance(value, dict):
            out.update(key_sources(value, path, dotted))
    return out


class Section:
    """Typed access to one table of a TOML file, with errors naming file and dotted key.

    `path` is the file being loaded (where a missing key is reported); `sources` maps the dotted keys of a
    table built from several files (a task file and what it `extends`) to the file each is written in,
    which is the file an error about that key names. Every key asked for (`has`, `raw`, `number`, ...,
    `section`, `declare`) is recorded in `asked`, one set shared by all the sections of one file, which
    `check_known_keys` compares with the keys the file has."""

    def __init__(self, path: Path, data: dict[str, Any], prefix: str = "",
                 sources: Mapping[str, Path] | None = None, asked: set[str] | None = None) -> None:
        self.path, self.data, self.prefix = path, data, prefix
        self.sources: Mapping[str, Path] = sources if sources is not None else {}
        self.asked: set[str] = asked if asked is not None else set()

    def _key(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def _ask(self, key: str) -> str:
        dotted = self._key(key)
        self.asked.add(dotted)
        return dotted

    def file_of(self, key: str) -> Path:
        """The file `key` of this table is written in (the loaded file for a key it does not have)."""
        return self.sources.get(self._key(key), self.path)

    def declare(self, *keys: str) -> None:
        """Mark keys as known without reading them (a key the loader consumed before the tables were built)."""
        for key in keys:
            self._ask(key)

    def has(self, key: str) -> bool:
        self._ask(key)
        return key in self.data

    def section(self, key: str) -> Section:
        dotted = self._ask(key)
        if key not in self.data:
            raise ConfigError(self.path, dotted, f"a [{dotted}] table (it is missing)")
        value = self.data[key]
        if not isinstance(value, dict):
            raise ConfigError(self.file_of(key), dotted, "a table", value)
        return Section(self.path, value, dotted, self.sources, self.asked)

    def keys(self) -> list[str]:
        """The keys this table has (not marked as asked for)."""
        return list(self.data.keys())

    def raw(self, key: str) -> Any:
        dotted = self._ask(key)
        if key not in self.data:
            # a missing key is often a misspelt one: name a close key of this table nothing has asked for
            unasked = [k for k in self.keys() if self._key(k) not in self.asked]
            near = difflib.get_close_matches(key, unasked, n=1, cutoff=0.8)
            hint = f"; is '{near[0]}' a misspelling of it?" if near else ""
            raise ConfigError(self.path, dotted, f"a value (key is missing{hint})")
        return self.data[key]

    def string(self, key: str, allowed: Sequence[str] | None = None) -> str:
        value = self.raw(key)
        if not isinstance(value, str):
            raise ConfigError(self.file_of(key), self._key(key), "a string", value)
        if allowed is not None and value not in allowed:
            raise ConfigError(self.file_of(key), self._key(key), f"one of {list(allowed)}", value)
        return value

    def boolean(self, key: str) -> bool:
        value = self.raw(key)
        if not isinstance(value, bool):
            raise ConfigError(self.file_of(key), self._key(key), "true or false", value)
        return value

    def number(self, key: str, low: float | None = None, high: float | None = None,
               default: float | None = None) -> float:
        self._ask(key)
        if key not in self.data and default is not None:
            return float(default)
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, int | float) or not _finite(value):
            raise ConfigError(self.file_of(key), self._key(key), "a finite number", value)
        if (low is not None and value < low) or (high is not None and value > high):
            raise ConfigError(self.file_of(key), self._key(key), f"a number in [{low}, {high}]", value)
        return float(value)

    def integer(self, key: str, low: int | None = None, high: int | None = None) -> int:
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(self.file_of(key), self._key(key), "an integer", value)
        if (low is not None and value < low) or (high is not None and value > high):
            raise ConfigError(self.file_of(key), self._key(key), f"an integer in [{low}, {high}]", value)
        return value

    def array(self, key: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        value = self.raw(key)
        try:
            # numbers only: not true/false, strings or dates (which a float conversion would take or mangle)
            raw = np.asarray(value)
            if raw.dtype.kind not in "iuf":
                raise TypeError(f"dtype {raw.dtype}")
            arr = raw.astype(float)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ConfigError(self.file_of(key), self._key(key), "an array of numbers", value) from exc
        if shape is not None and arr.shape != shape:
            raise ConfigError(self.file_of(key), self._key(key), f"an array of shape {shape}", f"shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ConfigError(self.file_of(key), self._key(key), "finite numbers", value)
        return arr

    def strings(self, key: str) -> list[str]:
        value = self.raw(key)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(self.file_of(key), self._key(key), "a list of strings", value)
        return list(value)


def _finite(value: int | float) -> bool:
    """Whether a TOML number is finite as a float (an integer too large for one is not)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def check_known_keys(root: Section, optional_tables: Mapping[str, Sequence[str]] | None = None) -> None:
    """Raise a ConfigError for the first key of `root`'s file that no loader asked for.

    `optional_tables` maps the dotted names of tables that only some commands read (and so no loader has
    asked for) to their keys: such a table is known, and so are its listed keys and listed subtables. The
    error names the file the key is written in, the dotted key and the keys allowed beside it."""
    optional = dict(optional_tables or {})
    asked = root.asked

    def allowed(prefix: str) -> list[str]:
        names = set(optional.get(prefix, ()))
        for dotted in (*asked, *optional):
            parent, _, name = dotted.rpartition(".")
            if parent == prefix:
                names.add(name)
        return sorted(names)

    def walk(data: Mapping[str, Any], prefix: str) -> None:
        for key, value in data.items():
            dotted = f"{prefix}.{key}" if prefix else key
            if dotted in optional or dotted in asked:
                if isinstance(value, dict):
                    walk(value, dotted)
            elif key not in optional.get(prefix, ()):
                raise ConfigError(root.sources.get(dotted, root.path), dotted,
                                  f"a known key, one of {allowed(prefix)}")

    walk(root.data, root.prefix)
