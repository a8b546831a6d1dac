"""The gateway's counters and their Prometheus text exposition (format 0.0.4), without a client library.

Pure: the hub bumps counters on its event loop, ``render`` turns them into the
text ``GET /metrics`` returns.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

# Lag buckets (seconds) from a loopback message (sub-millisecond) to a stalled pipeline.
LAG_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0)


@dataclass
class Histogram:
    buckets: tuple[float, ...] = LAG_BUCKETS
    counts: list[int] = field(default_factory=lambda: [0] * len(LAG_BUCKETS))
    total: float = 0.0
    n: int = 0

    def observe(self, value: float) -> None:
        value = max(0.0, value)
        self.total += value
        self.n += 1
        for i, bound in enumerate(self.buckets):
            if value <= bound:
                self.counts[i] += 1
                break


def _labels(**labels: str) -> str:
    if not labels:
        return ""
    inner = ",".join(f'{k}="{_escape(v)}"' for k, v in sorted(labels.items()))
    return "{" + inner + "}"


def _escape(value: str) -> str:
    return value.replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


def _num(value: float) -> str:
    if isinstance(value, int) or (math.isfinite(value) and value == int(value) and abs(value) < 1e15):
        return str(int(value))
    return repr(float(value))


@dataclass
class Metrics:
    """Counters of one gateway process."""

    messages_in: dict[str, int] = field(default_factory=dict)  # channel -> count from the bus
    messages_out: dict[tuple[str, str], int] = field(default_factory=dict)  # (channel, sink) -> count sent
    dropped: dict[str, int] = field(default_factory=dict)  # channel -> skipped for slow viewers
    invalid_in: int = 0  # bus payloads the gateway could not decode (dead-lettered)
    dead_letters: dict[str, int] = field(default_factory=dict)  # service -> dead letters seen on the bus
    lag: dict[str, Histogram] = field(default_factory=dict)  # channel -> sender ts to gateway loop
    # accepted | invalid | too_large | rate_limited | conflict | unavailable
    requests: dict[str, int] = field(default_factory=dict)
    viewers: dict[str, int] = field(default_factory=lambda: {"ws": 0, "mjpeg": 0})
    viewers_total: dict[str, int] = field(default_factory=lambda: {"ws": 0, "mjpeg": 0})
    slow_viewers_closed: int = 0
    # More families from parts that keep their own figures (the Foxglove endpoint): (name, type, help, value).
    extra: list[Callable[[], list[tuple[str, str, str, float]]]] = field(default_factory=list)

    def count_in(self, channel: str, lag_s: float | None) -> None:
        self.messages_in[channel] = self.messages_in.get(channel, 0) + 1
        if lag_s is not None:
            self.lag.setdefault(channel, Histogram()).observe(lag_s)

    def count_out(self, channel: str, sink: str, n: int = 1) -> None:
        key = (channel, sink)
        self.messages_out[key] = self.messages_out.get(key, 0) + n

    def count_drop(self, channel: str) -> None:
        self.dropped[channel] = self.dropped.get(channel, 0) + 1

    def count_dead_letter(self, service: str) -> None:
        self.dead_letters[service] = self.dead_letters.get(service, 0) + 1

    def count_request(self, result: str) -> None:
        self.requests[result] = self.requests.get(result, 0) + 1

    def viewer(self, kind: str, delta: int) -> None:
        self.viewers[kind] = self.viewers.get(kind, 0) + delta
        if delta > 0:
            self.viewers_total[kind] = self.viewers_total.get(kind, 0) + delta

    def render(self, *, games: dict[str, int], bus_connected: bool, bus_dropped: int = 0) -> str:
        """Prometheus text format; every family has HELP and TYPE lines."""
        out: list[str] = []

        def family(name: str, kind: str, help_text: str, samples: Iterable[tuple[str, float]]) -> None:
            out.append(f"# HELP {name} {help_text}")
            out.append(f"# TYPE {name} {kind}")
            out.extend(f"{name}{labels} {_num(v)}" for labels, v in samples)

        p = "pegtwin_gateway_"
        family(p + "messages_in_total", "counter", "Bus messages received, per channel.",
               ((_labels(channel=c), n) for c, n in sorted(self.messages_in.items())))
        family(p + "messages_out_total", "counter", "Messages sent to viewers, per channel and sink (ws, mjpeg).",
               ((_labels(channel=c, sink=s), n) for (c, s), n in sorted(self.messages_out.items())))
        family(p + "viewer_drops_total", "counter", "Telemetry messages skipped because a viewer fell behind.",
               ((_labels(channel=c), n) for c, n in sorted(self.dropped.items())))
        family(p + "invalid_messages_total", "counter", "Bus payloads the gateway rejected to its dead-letter topic.",
               [("", self.invalid_in)])
        family(p + "dead_letters_total", "counter", "Dead letters seen on the bus, per rejecting service.",
               ((_labels(service=s), n) for s, n in sorted(self.dead_letters.items())))
        family(p + "requests_total", "counter", "Game requests received over HTTP, per result.",
               ((_labels(result=r), n) for r, n in sorted(self.requests.items())))
        family(p + "viewers", "gauge", "Connected viewers, per kind (ws, mjpeg).",
               ((_labels(kind=k), n) for k, n in sorted(self.viewers.items())))
        family(p + "viewers_total", "counter", "Viewers that ever connected, per kind.",
               ((_labels(kind=k), n) for k, n in sorted(self.viewers_total.items())))
        family(p + "slow_viewers_closed_total", "counter",
               "WebSockets closed because their backlog of state grew too big.",
               [("", self.slow_viewers_closed)])
        family(p + "games", "gauge", "Games the gateway holds, per phase.",
               ((_labels(phase=ph), n) for ph, n in sorted(games.items())))
        family(p + "bus_connected", "gauge", "1 while the gateway's bus is connected to the broker.",
               [("", 1 if bus_connected else 0)])
        family(p + "bus_dropped_total", "counter", "QoS 0 messages the bus dropped because its queue was full.",
               [("", bus_dropped)])
        for source in self.extra:
            for fam_name, fam_kind, fam_help, value in source():
                family(fam_name, fam_kind, fam_help, [("", value)])
        name = p + "lag_seconds"
        out.append(f"# HELP {name} Sender timestamp to the gateway's event loop, per channel.")
        out.append(f"# TYPE {name} histogram")
        for channel, h in sorted(self.lag.items()):
            cumulative = 0
            for bound, n in zip(h.buckets, h.counts, strict=True):
                cumulative += n
                out.append(f"{name}_bucket{_labels(channel=channel, le=repr(bound))} {cumulative}")
            out.append(f'{name}_bucket{_labels(channel=channel, le="+Inf")} {h.n}')
            out.append(f"{name}_sum{_labels(channel=channel)} {h.total!r}")
            out.append(f"{name}_count{_labels(channel=channel)} {h.n}")
        return "\n".join(out) + "\n"
