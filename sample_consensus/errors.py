"""The one error type the package raises for input a user can fix."""


class InputError(ValueError):
    """
    Bad configuration, command line, topology or message content.

    The message names the offending key or quantity, its value and the rule it breaks, so that the
    command line can print it as one line and exit with status 2.
    """


def optional(module: str, extra: str):
    """
    Import ``module`` of an optional part of the package, or say which extra installs it.

    A robot computer may install only what an agent needs; the synthesis (cvxpy), the figures
    (matplotlib) and the bags (mcap, rosbags) are extras of that name (setup.py).
    """
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise InputError(
            f"{extra}: needs {error.name or module}, which is not installed "
            f"(pip install 'sample_consensus[{extra}]')"
        ) from None


def brief(value) -> str:
    """Return a bounded repr of ``value`` for an error message, whatever its size."""
    import reprlib

    return reprlib.repr(value)
