"""Runs the ``kinred`` command in a subprocess for the CLI tests of the codec modules."""

import subprocess
import sys


def kinred(*args, ok=True):
    """``python -m kinred_rs.cli ARGS``; asserts it succeeded (``ok``) or failed."""
    p = subprocess.run([sys.executable, "-m", "kinred_rs.cli", *map(str, args)], capture_output=True, text=True)
    assert (p.returncode == 0) == ok, p.stderr
    return p
