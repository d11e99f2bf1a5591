"""The project's user-facing error type."""


class NerfreachError(ValueError):
    """A user mistake (bad file, bad value); the CLI prints its message on one line.

    It subclasses ``ValueError`` so library callers may catch either.
    """
