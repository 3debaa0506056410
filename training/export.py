"""Entry point in the source tree; the code is :mod:`kinred_rs.training.export`, shipped in the
package so that ``kinred train`` works from an installed wheel (with the ``train`` extra)."""

from kinred_rs.training.export import *  # noqa: F401,F403
