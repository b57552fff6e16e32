"""Names of built-in vehicle kinds that code outside their plant modules needs: the schema's default kind and
the label of nodes no vehicle group holds.  (Nothing else outside ``plants/`` names a kind: it asks the
registry for a capability.)  No imports, so the schema can use them without loading any model.
"""

from __future__ import annotations

__all__ = ["LINEAR", "VIRTUAL"]

#: General linear agents (4.4), the default of ``agents.kind`` and ``groups[k].kind``.
LINEAR = "linear"
#: Chapter 2's virtual leader, and the label of nodes no vehicle group holds (chapter 3's curve centre).
VIRTUAL = "virtual"
