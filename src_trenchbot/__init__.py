"""trenchbot: autonomous inspection robots for underground cable trenches."""

__version__ = "0.1.0"
