"""Build hook: md-bench's dependencies, with md-envs from this checkout's envs/ (its own distribution).

A dependency on a local directory must be an absolute ``file://`` URL (PEP 508 has no relative paths), so
it cannot be written in pyproject.toml for every clone; it is computed here, from the root of the tree
being built, whenever pip or tox asks the backend for the metadata.
"""

from __future__ import annotations

from pathlib import Path

from hatchling.metadata.plugin.interface import MetadataHookInterface


class EnvsFromCheckout(MetadataHookInterface):
    """``md-envs[dmc] @ file:///<root>/envs``, then the list in ``[tool.hatch.metadata.hooks.custom]``."""

    def update(self, metadata: dict) -> None:
        """Fill the dynamic ``dependencies`` field."""
        envs = Path(self.root, "envs").resolve()
        metadata["dependencies"] = [f"md-envs[dmc] @ {envs.as_uri()}", *self.config["dependencies"]]
