"""The torch peer of the LSTM benches, built from a kinred weights document (shared by
``test_bench_lstm.py`` and ``test_bench_teleop.py``)."""

import torch
from torch import nn


def torch_net(doc: dict, dtype: torch.dtype) -> tuple[nn.LSTM, nn.Linear]:
    """``nn.LSTM(batch_first=True)`` + ``nn.Linear(H, 1)`` holding the document's weights."""
    lstm = nn.LSTM(doc["input_size"], doc["hidden_size"], doc["num_layers"], batch_first=True).double()
    head = nn.Linear(doc["hidden_size"], 1).double()
    with torch.no_grad():
        for i, layer in enumerate(doc["layers"]):
            for name, value in layer.items():
                getattr(lstm, f"{name}_l{i}").copy_(torch.tensor(value, dtype=torch.float64))
        head.weight.copy_(torch.tensor(doc["head"]["weight"], dtype=torch.float64))
        head.bias.copy_(torch.tensor(doc["head"]["bias"], dtype=torch.float64))
    return lstm.to(dtype).eval(), head.to(dtype).eval()
