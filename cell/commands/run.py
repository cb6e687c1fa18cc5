"""`gopt-cell run` (not implemented yet)."""

from policy.errors import InputError

HELP = "run (not implemented yet)"


def add_arguments(parser):
    pass


def run(args):
    raise InputError("'run' is not implemented yet")
