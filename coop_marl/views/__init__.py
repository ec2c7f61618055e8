"""What each arm knows and what the env keeps per step: the records (:class:`LocalView`,
:class:`ObstaclePoint`, :class:`Snapshot`, :class:`NeighbourTables`, :class:`EnvState`) and the
assembly of the flat observation (:mod:`coop_marl.views.observation`)."""

from .records import EnvState, LocalView, NeighbourTables, ObstaclePoint, Snapshot

__all__ = ["EnvState", "LocalView", "NeighbourTables", "ObstaclePoint", "Snapshot"]
