"""Reading a YAML file with errors a user can act on."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import InputError


#: Largest config or topology file read (a 2000-agent topology is about 16 MB of YAML).
MAX_FILE_BYTES = 32 * 1024 * 1024


class _AliasRefused(yaml.YAMLError):
    """An alias in a file: ``*name`` can grow a small file into gigabytes, so none is read."""


class _PlainLoader(yaml.SafeLoader):
    """The safe loader without aliases."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            line, anchor = event.start_mark.line + 1, event.anchor[:40]
            raise _AliasRefused(f"line {line} has the alias *{anchor}; aliases are not accepted, "
                                "write the value out")
        return super().compose_node(parent, index)


def read_yaml(path: str | Path, what: str) -> Any:
    """Parse a YAML file, or raise InputError naming ``what`` (the key or role of the file)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size <= MAX_FILE_BYTES:
            return yaml.load(path.read_bytes().decode("utf-8"), Loader=_PlainLoader)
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
