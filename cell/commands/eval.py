"""`gopt-cell eval` (not implemented yet)."""

from policy.errors import InputError

HELP = "eval (not implemented yet)"


def add_arguments(parser):
    pass


def run(args):
    raise InputError("'eval' is not implemented yet")
