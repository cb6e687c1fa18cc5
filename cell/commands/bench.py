"""`gopt-cell bench` (not implemented yet)."""

from policy.errors import InputError

HELP = "bench (not implemented yet)"


def add_arguments(parser):
    pass


def run(args):
    raise InputError("'bench' is not implemented yet")
