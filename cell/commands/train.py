"""`gopt-cell train` (not implemented yet)."""

from policy.errors import InputError

HELP = "train (not implemented yet)"


def add_arguments(parser):
    pass


def run(args):
    raise InputError("'train' is not implemented yet")
