"""Runnable examples (`python examples/NAME.py --help`) and the example policy plug-in
`examples.corner_policy:CornerPolicy` (a package so `--policy examples.corner_policy:...`
imports from the repository root)."""
