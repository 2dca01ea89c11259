"""The one exception type the command line turns into a one-line message (exit status 2)."""


class UserError(Exception):
    """An error in the user's input (a bad file, a bad argument): printed as one line, never a traceback."""
