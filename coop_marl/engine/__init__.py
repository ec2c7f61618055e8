"""One system over the arms of K scenario copies: the vector engine (``docs/learning.md``).

:class:`VectorSystem` (:mod:`.system`) steps every copy's arms at once. Its two per-copy parts
sit one level down: the closest points of every copy's world (:mod:`.distances`) and the
messages of every copy's channel (:mod:`.messages`).
"""

from .system import VectorSystem, engine_unsupported

__all__ = ["VectorSystem", "engine_unsupported"]
