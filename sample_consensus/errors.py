"""The one error type the package raises for input a user can fix."""


class InputError(ValueError):
    """
    Bad configuration, command line, topology or message content.

    The message names the offending key or quantity, its value and the rule it breaks, so that the
    command line can print it as one line and exit with status 2.
    """


def brief(value) -> str:
    """Return a bounded repr of ``value`` for an error message, whatever its size."""
    import reprlib

    return reprlib.repr(value)
