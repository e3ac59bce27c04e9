"""The default asset, found through the ``vvcast.default_asset`` entry point group (pyproject.toml), so that the
server never imports the package that makes its content: the project's demo (``assets``) registers itself there,
and an installation may register its own content instead."""

from __future__ import annotations

from importlib.metadata import entry_points
from pathlib import Path

from server.asset.errors import AssetError

ENTRY_POINT_GROUP = "vvcast.default_asset"


def default_asset_path() -> Path:
    """The path of the default asset (a callable registered in ``vvcast.default_asset`` returns it; the first by
    name when several are). AssetError when none is registered."""
    found = sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)
    if not found:
        raise AssetError(
            "<default asset>",
            f"nothing is registered in the {ENTRY_POINT_GROUP!r} entry point group "
            "(install the project with 'pip install -e .', or give --asset PATH)",
        )
    return Path(found[0].load()())
