"""`gopt-cell video` (not implemented yet)."""

from policy.errors import InputError

HELP = "video (not implemented yet)"


def add_arguments(parser):
    pass


def run(args):
    raise InputError("'video' is not implemented yet")
