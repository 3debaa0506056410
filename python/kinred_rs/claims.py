"""The thesis's claims that the report sets beside our numbers, with where each is stated.

Each claim says which codec it is about: many of chapter 3's figures are the LSTM's, with the
PD codec described only relative to it ("lower than", "about 3 dB less"). Later codecs add
their claims here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional


@dataclass(frozen=True)
class Claim:
    key: str
    what: str
    codec: str
    dataset: str
    signal: str
    k: float
    rate: Optional[float]  # fraction, None when the thesis gives none
    hpw_psnr_db: Optional[float]
    source: str
    note: str = ""


CLAIMS: tuple[Claim, ...] = (
    Claim("pd-velocity-foam-tap", "PD velocity, tapping on foam", "pd", "foam_tap", "velocity", 0.10,
          None, 39.0,
          "§5.4 (Fig. 5.5): k-means, hierarchical and PD about 39 dB; §3.7: LSTM's 42.5 dB is higher than PD",
          "rate only as 'higher than the LSTM's 42.8 %' (§3.5, Fig. 3.8a)"),
    Claim("pd-force-foam-tap", "PD force, tapping on foam", "pd", "foam_tap", "force", 0.10,
          None, 24.0, "§5.4 (Fig. 5.6): k-means' 30 dB is '6 dB greater than PD'; §3.5: PD minimum 21 dB",
          "rate only as 'similar to the LSTM's for k in [0.1, 0.15]' (§3.5, Fig. 3.9a)"),
    Claim("lstm-velocity-foam-tap", "LSTM velocity, tapping on foam (for comparison)", "lstm", "foam_tap", "velocity",
          0.10, 0.428, 42.5, "§3.4, §3.7", "PD is said to be above this rate"),
    Claim("lstm-force-foam-tap", "LSTM force, tapping on foam (for comparison)", "lstm", "foam_tap", "force",
          0.10, 0.386, 22.0, "§3.7 (38.6 %; §3.4 says 40.4 %)"),
    Claim("drag-velocity-foam", "velocity, dragging on foam", "lstm", "foam_drag", "velocity", 0.10,
          0.446, 40.0, "§3.6 (Fig. 3.10)", "reported for the LSTM codec"),
    Claim("drag-force-foam", "force, dragging on foam", "lstm", "foam_drag", "force", 0.10,
          0.768, 33.0, "§3.6 (Fig. 3.11)", "reported for the LSTM codec; 'over 75 %' needed when dragging"),
    Claim("drag-velocity-marble", "velocity, dragging on marble", "lstm", "marble_drag", "velocity", 0.10,
          0.411, None, "§3.7", "reported for the LSTM codec"),
    Claim("drag-force-marble", "force, dragging on marble", "lstm", "marble_drag", "force", 0.10,
          0.374, None, "§3.7", "reported for the LSTM codec"),
)
