"""Reading the TOML files of the orchestration layer (systems, scenarios, campaigns)."""

from __future__ import annotations

from pathlib import Path

try:  # Python >= 3.11
    import tomllib as _toml
except ImportError:  # pragma: no cover - Python 3.10 (tomli is a dependency there)
    import tomli as _toml


def builtin_names(folder: Path) -> list[str]:
    return sorted(p.stem for p in folder.glob("*.toml"))


def resolve(ref: str | Path, folder: Path, what: str, error: type[Exception]) -> Path:
    """A file path as given, or the built-in `folder/<ref>.toml`; else `error` listing both."""
    p = Path(ref)
    if p.is_file():
        return p
    q = folder / f"{ref}.toml"
    if q.is_file():
        return q
    raise error(f"{what} {str(ref)!r} is neither a file nor a built-in {what}; built-in: "
                f"{', '.join(builtin_names(folder)) or 'none'}")


def read_toml(path: Path, what: str, error: type[Exception]) -> tuple[dict, str]:
    """(document, text) of a TOML file; `error` naming the file and the parser's message."""
    text = Path(path).read_text(encoding="utf-8")
    try:
        return _toml.loads(text), text
    except _toml.TOMLDecodeError as exc:
        raise error(f"{what} file {str(path)!r} is not valid TOML: {exc}") from None
