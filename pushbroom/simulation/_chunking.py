"""How the chunked engine cuts its arrays: chunk sizes and the ``chunks`` option (private)."""

from __future__ import annotations

import numpy as np

__all__ = ["chunk_sizes", "check_chunks"]


def chunk_sizes(n: int, size: int) -> list[int]:
    """Split ``n`` into chunks of `size` (the last one shorter)."""
    size = max(1, int(size))
    return [min(size, n - k) for k in range(0, n, size)]


def check_chunks(chunks: int | tuple[int, int] | None) -> tuple[int, int] | None:
    """`chunks` of `pushbroom.scale.simulate_chunked` as ``(rows, columns)``, or None when not given."""
    if chunks is None:
        return None
    if isinstance(chunks, (int, np.integer)) and not isinstance(chunks, bool):
        pair = (int(chunks), int(chunks))
    else:
        try:
            pair = tuple(int(c) for c in chunks)
        except (TypeError, ValueError):
            raise ValueError(f"chunks must be a positive integer or a pair (rows, columns), got {chunks!r}") from None
        if len(pair) != 2 or any(isinstance(c, bool) for c in chunks):
            raise ValueError(f"chunks must be a positive integer or a pair (rows, columns), got {chunks!r}")
    if min(pair) < 1:
        raise ValueError(f"chunks must be positive, got {chunks!r}")
    return pair
