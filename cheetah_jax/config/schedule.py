"""Contact schedules written as letters, one per phase: ``D`` both feet down, ``F`` front only, ``H`` hind only,
``.`` flight. A schedule is the ``(P, 2)`` 0/1 array of per-phase contact bits (columns: front, hind), e.g.
``"H.F." <-> [[0, 1], [0, 0], [1, 0], [0, 0]]`` (a bound).
"""

from __future__ import annotations

import numpy as np

PHASE_LETTERS: dict[str, tuple[int, int]] = {"D": (1, 1), "F": (1, 0), "H": (0, 1), ".": (0, 0)}
_LETTER_OF = {bits: letter for letter, bits in PHASE_LETTERS.items()}


def sequence_label(schedule) -> str:
    """``[[1, 1], [0, 0], [1, 0]] -> "D.F"``."""
    return "".join(_LETTER_OF[(int(front), int(hind))] for front, hind in np.asarray(schedule))


def parse_sequence(label: str) -> np.ndarray:
    """``"D.F" -> [[1, 1], [0, 0], [1, 0]]``; a ValueError names a letter outside ``D F H .``."""
    unknown = sorted(set(label) - set(PHASE_LETTERS))
    if unknown:
        raise ValueError(f"schedule '{label}' has letters {unknown}: "
                         "use D (both feet), F (front), H (hind), . (flight)")
    return np.array([PHASE_LETTERS[letter] for letter in label], dtype=float).reshape(len(label), 2)
