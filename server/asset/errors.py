"""The one error every asset loader raises for a bad file."""

from __future__ import annotations

from pathlib import Path


class AssetError(ValueError):
    """An asset file is missing, truncated, malformed or inconsistent. The message names file and fault."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self):  # picklable with both arguments (the importer's worker processes raise it)
        return (type(self), (self.path, self.problem))
