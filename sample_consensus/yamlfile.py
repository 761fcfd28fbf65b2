"""Reading a YAML file with errors a user can act on."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import InputError


#: Largest config or topology file read (a 2000-agent topology is about 16 MB of YAML).
MAX_FILE_BYTES = 32 * 1024 * 1024


#: The safe loader in C (libyaml) where PyYAML has it: a 100,000-value list took 8.7 s in the
#: Python one, about a fifth of that in C.
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _AliasRefused(yaml.YAMLError):
    """An alias in a file: ``*name`` can grow a small file into gigabytes, so none is read."""


def _load_without_aliases(text: str) -> Any:
    """
    Parse ``text`` with the safe loader, refusing it if it holds an alias.

    The events come in the order of the text and as many as it has (an alias is one event, not
    its expansion), so an alias is refused before anything is built.
    """
    for event in yaml.parse(text, Loader=_SAFE_LOADER):
        if isinstance(event, yaml.AliasEvent):
            line, anchor = event.start_mark.line + 1, event.anchor[:40]
            raise _AliasRefused(f"line {line} has the alias *{anchor}; aliases are not accepted, "
                                "write the value out")
    return yaml.load(text, Loader=_SAFE_LOADER)


def read_yaml(path: str | Path, what: str) -> Any:
    """Parse a YAML file, or raise InputError naming ``what`` (the key or role of the file)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size <= MAX_FILE_BYTES:
            return _load_without_aliases(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as error:
        raise InputError(f"{what}: {path} is not UTF-8 text (byte {error.start})") from None
    except OSError as error:
        raise InputError(f"{what}: cannot read {path}: {error.strerror}") from None
    except _AliasRefused as error:
        raise InputError(f"{what}: {path}: {error}") from None
    except yaml.YAMLError as error:
        raise InputError(
            f"{what}: {path} is not valid YAML ({error.__class__.__name__})"
        ) from None
    raise InputError(f"{what}: {path} has {size} bytes, more than the "
                     f"{MAX_FILE_BYTES // 2**20} MiB a config or topology file may have")
