"""Time axes with the log's events on them, and the events figure itself (STATUSTEXT-like texts by time)."""

from __future__ import annotations

from collections.abc import Sequence

from matplotlib.axes import Axes
from matplotlib.figure import Figure

from flightstack.plots.flight_data import FlightData, LogEvent

#: severity → colour of its marks: errors and worse red, warnings orange, the rest grey
_WARNING = 4
#: events closer than this fraction of the flight share one label on a time axis
LABEL_WINDOW = 0.01
LABEL_CHARS = 48


def severity_colour(severity: int) -> str:
    return "tab:red" if severity < _WARNING else "tab:orange" if severity == _WARNING else "0.55"


def is_mode_change(event: LogEvent) -> bool:
    return event.text.startswith("Mode ")


def label_groups(events: Sequence[LogEvent], window_s: float) -> list[tuple[float, int, str]]:
    """The events worth naming on a time axis (mode changes, warnings and worse), those within
    ``window_s`` of the group's first merged into one label: (time, worst severity, texts joined)."""
    groups: list[tuple[float, int, str]] = []
    for e in events:
        if not (is_mode_change(e) or e.severity <= _WARNING):
            continue
        if groups and e.t_s - groups[-1][0] <= window_s:
            t0, severity, text = groups[-1]
            groups[-1] = (t0, min(severity, e.severity), f"{text} · {e.text}")
        else:
            groups.append((e.t_s, e.severity, e.text))
    return groups


def mark_events(ax: Axes, events: Sequence[LogEvent], label_window_s: float | None) -> None:
    """A vertical line at each event; with a ``label_window_s``, mode changes and warnings named at the top
    (those that close together in one label)."""
    for e in events:
        ax.axvline(e.t_s, color=severity_colour(e.severity), lw=0.8, ls=":", zorder=0)
    if label_window_s is None:
        return
    for t_s, severity, text in label_groups(events, label_window_s):
        text = text if len(text) <= LABEL_CHARS else text[:LABEL_CHARS - 1] + "…"
        ax.text(t_s, 0.98, f"{text} ", transform=ax.get_xaxis_transform(), rotation=90, va="top",
                ha="right", fontsize=6, color=severity_colour(severity), clip_on=True)


def time_figure(data: FlightData, title: str, rows: int, height_in: float = 2.4) -> tuple[Figure, list[Axes]]:
    """A figure of ``rows`` stacked axes sharing the time axis (seconds), events marked on each."""
    fig = Figure(figsize=(11, 1.0 + height_in * rows), layout="constrained")
    axes = list(fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0])
    fig.suptitle(f"{title} — {data.name}")
    window = LABEL_WINDOW * (data.t_s[-1] - data.t_s[0])
    for i, ax in enumerate(axes):
        mark_events(ax, data.events, window if i == 0 else None)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(data.t_s[0], data.t_s[-1])
    return fig, axes


def events_figure(data: FlightData) -> Figure:
    """Every event as a point at its time and severity, with its text."""
    fig = Figure(figsize=(11, max(3.0, 1.5 + 0.22 * len(data.events))), layout="constrained")
    ax = fig.add_subplot()
    fig.suptitle(f"Events — {data.name}  (red: error or worse, orange: warning, grey: information)")
    mid_s = 0.5 * (data.t_s[0] + data.t_s[-1])
    for i, e in enumerate(data.events):
        ax.plot(e.t_s, i, "o", color=severity_colour(e.severity), ms=4)
        left = e.t_s > mid_s                        # the later half's texts run leftwards, inside the axes
        ax.annotate(f"{e.t_s:.2f} s  [{e.severity}] {e.text}", (e.t_s, i), xytext=(-6 if left else 6, 0),
                    textcoords="offset points", va="center", ha="right" if left else "left", fontsize=7)
    ax.set_xlim(data.t_s[0], data.t_s[-1])
    ax.set_ylim(len(data.events), -1)
    ax.set_yticks([])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("event, in order")
    ax.grid(True, axis="x", alpha=0.3)
    return fig
