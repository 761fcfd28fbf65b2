"""Reading a YAML file with errors a user can act on."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import InputError


def read_yaml(path: str | Path, what: str) -> Any:
    """Parse a YAML file, or raise InputError naming ``what`` (the key or role of the file)."""
    path = Path(path)
    try:
        return yaml.safe_load(path.read_text())
    except OSError as error:
        raise InputError(f"{what}: cannot read {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise InputError(
            f"{what}: {path} is not valid YAML ({error.__class__.__name__})"
        ) from None
