"""`gopt-cell sweep` (not implemented yet)."""

from policy.errors import InputError

HELP = "sweep (not implemented yet)"


def add_arguments(parser):
    pass


def run(args):
    raise InputError("'sweep' is not implemented yet")
