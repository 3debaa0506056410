"""Entry point in the source tree; the code is :mod:`kinred_rs.training.train_lstm`, shipped in the
package so that ``kinred train`` works from an installed wheel (with the ``train`` extra)."""

from kinred_rs.training.train_lstm import *  # noqa: F401,F403
from kinred_rs.training.train_lstm import main

if __name__ == "__main__":
    raise SystemExit(main())
