"""One exception type for bad user input, so the CLI can print one clear line."""


class CuebenchError(ValueError):
    """Raised when user data or arguments are unusable; the message names the problem.

    Parameters
    ----------
    message : str
        One line, starting with the name of the offending input.
    """
