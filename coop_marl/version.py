"""The package's version (also ``coop_marl.__version__``); every record a run writes carries it."""

__version__ = "0.1.0"
