"""What every recording shares: opening the stream, sending time series, and the views and layouts built on them.

Time series go out with ``send_columns`` (whole arrays, one call per entity). Timelines: ``frame`` (frame index in
the episode; ``step`` for imagination and the true episodes) and ``time`` (seconds). A feature group ``G`` is one
profile segment (e.g. ``joint_pos``), logged under its feature's root (:data:`FEATURE_ROOTS`), one line per
dimension ``D``, named as the profile (e.g. ``joint_pos.LF_HAA``).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from rwmu_data.profile import Feature
from rwmu_models.model import ACTION_KEY, PRIVILEGED_KEY, STATE_KEY

FEATURE_ROOTS = {STATE_KEY: "state", PRIVILEGED_KEY: "privileged", "observation.command": "command",
                 ACTION_KEY: "action"}
EPISODE_SPACING_M = 1.5
"""Distance between the robots of side-by-side episodes (m, along y)."""


# ----------------------------------------------------------------------------------------------- recordings
def open_recording(app: str, *, save: Path | None = None, port: int = 9876) -> tuple[rr.RecordingStream, str | None]:
    """A new recording, streaming to ``save`` (headless) or to a gRPC server bound to 127.0.0.1.

    Returns:
        (recording, viewer URL; None when saving).
    """
    rec = rr.RecordingStream(f"rwmu_{app}", recording_id=uuid.uuid4())
    if save is not None:
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        rec.save(save)
        return rec, None
    _check_port_free(port)
    sink = rr.GrpcServerSink(bind_ip="127.0.0.1", port=port)
    rec.set_sinks(sink)
    return rec, sink.uri


def _check_port_free(port: int) -> None:
    """Fail now, not after "serving on ..." with a server that never bound (rerun does not say)."""
    import socket

    from rwmu_data.errors import RwmuError

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError as e:
            raise RwmuError(f"port {port} on 127.0.0.1 is in use ({e.strerror}); pass --port with a free one, or "
                            "--save FILE.rrd") from None


def time_indexes(steps: np.ndarray, fps: float, timeline: str = "frame") -> list[rr.TimeColumn]:
    """The two timelines of ``steps``: their index on ``timeline`` and their ``time`` in seconds."""
    steps = np.asarray(steps, dtype=np.int64)
    return [rr.TimeColumn(timeline, sequence=steps), rr.TimeColumn("time", duration=steps / fps)]


def send_series(rec: rr.RecordingStream, path: str, steps: np.ndarray, values: np.ndarray, fps: float,
                names: Sequence[str] | None = None, colors=None, widths=None, timeline: str = "frame") -> None:
    """Send (T,) or (T, K) values as K named lines of one entity, in one ``send_columns`` call."""
    values = np.asarray(values, dtype=np.float64)
    values = values[:, None] if values.ndim == 1 else values
    style = {k: v for k, v in (("names", names), ("colors", colors), ("widths", widths)) if v is not None}
    if style:
        rec.log(path, rr.SeriesLines(**style), static=True)
    rec.send_columns(path, indexes=time_indexes(steps, fps, timeline), columns=rr.Scalars.columns(scalars=values))


# ----------------------------------------------------------------------------------------------- features
@dataclass(frozen=True)
class Group:
    """A run of a feature's dimensions shown together: one profile segment."""

    key: str
    """Feature key, e.g. ``observation.state``."""
    name: str
    """Entity-friendly label, e.g. ``joint_pos``."""
    dims: slice
    names: tuple[str, ...]

    @property
    def path(self) -> str:
        return f"{FEATURE_ROOTS.get(self.key, self.key)}/{self.name}"


def feature_groups(feature: Feature) -> list[Group]:
    """One :class:`Group` per segment, labelled by its dimensions' common name prefix (else ``stream.field``)."""
    groups, seen, start = [], set(), 0
    for seg in feature.segments:
        label = os.path.commonprefix(list(seg.names)).rstrip("._") if seg.dim > 1 else seg.names[0]
        if not label or label in seen:
            label = f"{seg.stream}.{seg.field}"
        seen.add(label)
        groups.append(Group(feature.key, label, slice(start, start + seg.dim), seg.names))
        start += seg.dim
    return groups


# ----------------------------------------------------------------------------------------------- layouts
def series_view(path: str, series: int, name: str | None = None, legend_max: int = 6, **kw) -> rrb.TimeSeriesView:
    """A time-series view whose legend is hidden when it would list more than ``legend_max`` series (12 joint
    names covered half the plot); hovering still names each line."""
    name = name or path
    if series <= legend_max:
        return rrb.TimeSeriesView(origin=path, name=name, **kw)
    return rrb.TimeSeriesView(origin=path, name=f"{name} ({series}, hover for names)",
                              plot_legend=rrb.PlotLegend(visible=False), **kw)


def robots_over_tabs(robots: list[str], tabs: list, name: str) -> rrb.Blueprint:
    """The episodes' layout: the robots in 3D (if any) beside the info pane, over one tab per episode."""
    top = [rrb.TextDocumentView(origin="info", name="info")]
    if robots:
        top.insert(0, rrb.Spatial3DView(origin="/", contents=robots, name=name))
    return rrb.Blueprint(rrb.Vertical(rrb.Horizontal(*top, column_shares=[3, 1][:len(top)]), rrb.Tabs(*tabs),
                                      row_shares=[2, 3]),
                         rrb.TimePanel(state="expanded"), collapse_panels=True)
