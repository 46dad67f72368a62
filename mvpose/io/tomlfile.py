"""Reading a TOML file with the project's one-line errors (calibrations, batch manifests)."""
from __future__ import annotations

import os
from pathlib import Path

try:  # Python 3.11+
    import tomllib as _toml
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as _toml  # type: ignore[no-redef]


def read_toml(path: str | os.PathLike, error: type[Exception], missing: str, invalid: str) -> dict:
    """The parsed document at ``path``; ``error(f"{path}: {missing}")`` when there is no such
    file, ``error(f"{path}: {invalid} (<the parser's first line>)")`` when it is not TOML."""
    p = Path(path)
    if not p.is_file():
        raise error(f"{p}: {missing}")
    try:
        return _toml.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, _toml.TOMLDecodeError) as e:
        raise error(f"{p}: {invalid} ({str(e).splitlines()[0]})") from None
