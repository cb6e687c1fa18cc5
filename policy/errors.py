"""The one exception type that means "the user asked for something invalid".

The CLI turns it into a one-line message on stderr and exit code 2; anything else
is a bug and keeps its traceback. `policy` is the lowest layer, so `perception` and
`cell` import it from here.
"""


class InputError(ValueError):
    """Invalid user input: bad argument, unreadable file, impossible configuration."""


def check_seed(seed) -> int:
    """`seed` as an int; InputError unless it is a non-negative integer (all numpy and torch take)."""
    if int(seed) != seed or seed < 0:
        raise InputError(f"a seed must be a non-negative integer, got {seed}")
    return int(seed)
