"""Entry points of the training pipelines; the code lives in :mod:`kinred_rs.training`."""
