"""Training of the learned codecs (needs the ``train`` extra: torch). Nothing here is imported
by ``kinred_rs`` itself, so the runtime needs no torch.

- :mod:`.labels`: PD labels (Table 2.2), the min-max scaler, windows, the split by time;
- :mod:`.train_lstm`: the LSTM transmit-flag models (window and streaming), their held-out
  evaluation against PD, the command behind ``kinred train lstm``;
- :mod:`.export`: the one writer of the weights format (docs/weights.md) and of golden files.

The repository's ``training/`` holds the entry points (``python -m training.train_lstm``).
"""
