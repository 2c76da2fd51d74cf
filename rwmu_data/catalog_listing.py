"""One row per version in a catalog: what ``rwmu-data list`` shows, as data (``--json``) or as text."""

from __future__ import annotations

from rwmu_data.catalog import Catalog

__all__ = ["list_versions"]


def list_versions(catalog: Catalog) -> list[dict]:
    """Every version of every dataset, oldest first within a name.

    A damaged version (:meth:`Catalog.problems` finds something) gets only ``dataset`` and ``problems``, so one
    bad version never hides the others; a healthy one gets its counts, hash, path and ``problems: []``.
    """
    rows = []
    for name in catalog.names():
        for v in catalog.versions(name):
            ref = f"{name}@v{v}"
            broken = catalog.problems(ref)
            if broken:
                rows.append({"dataset": ref, "problems": broken})
                continue
            lin = catalog.lineage(ref)
            rows.append({"dataset": ref, "profile": lin["profile"]["name"], "kind": lin["kind"],
                         "episodes": lin["episodes"], "frames": lin["frames"],
                         "frames_by_domain": lin.get("frames_by_domain", {}),
                         "frames_by_tier": lin.get("frames_by_tier", {}), "content_hash": lin["content_hash"],
                         "created": lin["created"], "path": str(catalog.path(ref)), "problems": []})
    return rows
