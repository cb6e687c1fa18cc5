"""The one exception type that means "the user asked for something invalid".

The CLI turns it into a one-line message on stderr and exit code 2; anything else
is a bug and keeps its traceback. `policy` is the lowest layer, so `perception` and
`cell` import it from here.
"""


class InputError(ValueError):
    """Invalid user input: bad argument, unreadable file, impossible configuration."""
