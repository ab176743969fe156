"""Package data of the foundation: ``materials.csv`` (table 1 of the paper)."""

__all__: list[str] = []
