"""Thin entry points: `python -m runners.<name>`.

muscoord is imported first of all, before any runner imports torch: it sets GOMP_SPINCOUNT,
which OpenMP reads only when torch loads it (muscoord/__init__.py says why).
"""

import muscoord  # noqa: F401
