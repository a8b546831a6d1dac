"""A service instance's Prometheus metrics, sent over the bus to the gateway's ``/metrics``.

Each family is what ``prometheus_client`` collects from the instance's registry: the family's
name and type, and its samples with their own names (``_total``, ``_bucket``, ``_sum``,
``_count``), labels and values. The gateway re-exposes them with ``service`` and ``instance``
labels added; units are those of Prometheus' conventions, named by the family's suffix.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, StringConstraints

from .base import TYPE_DOC, Message, Part
from .service import ServiceName

MetricName = Annotated[str, StringConstraints(pattern=r"^[a-zA-Z_:][a-zA-Z0-9_:]*$", max_length=200)]
LabelName = Annotated[str, StringConstraints(pattern=r"^[a-zA-Z_][a-zA-Z0-9_]*$", max_length=100)]
LabelValue = Annotated[str, StringConstraints(max_length=200)]
MAX_FAMILIES = 512
MAX_SAMPLES = 4096  # per family: a histogram's buckets for each of its label sets


class MetricSample(Part):
    """One time series' current value."""

    name: MetricName = Field(description="sample name: the family name, for counters with `_total`, for "
                             "histograms with `_bucket`, `_sum` or `_count`")
    labels: dict[LabelName, LabelValue] = Field(
        max_length=16, description="label names and values of this series (histogram buckets carry `le`, the "
        "bucket's upper bound in the family's unit or `+Inf`); never a game id, so series stay bounded")
    value: float = Field(description="the value in the family's base unit (seconds, bytes, a count or a ratio), "
                         "as the family's name says")


class MetricFamily(Part):
    """One metric family of the instance's registry."""

    name: MetricName = Field(description="family name with the `pegtwin_` prefix, without a counter's `_total`")
    kind: Literal["counter", "gauge", "histogram", "summary", "info", "stateset", "unknown"] = Field(
        description="Prometheus metric type of the family")
    help: str = Field(max_length=1000, description="what the family counts or measures, for a person")
    unit: str = Field(default="", max_length=32, description="the family's base unit when it declares one "
                      "(e.g. `seconds`), else empty")
    samples: list[MetricSample] = Field(max_length=MAX_SAMPLES, description="the family's series, in the order "
                                        "the registry collected them")


class MetricsReport(Message):
    """Periodic snapshot of one service instance's metrics registry (not retained)."""

    type: Literal["pegtwin.metrics"] = Field(default="pegtwin.metrics", description=TYPE_DOC)
    service: ServiceName = Field(description="the reporting service; equals the service in the topic")
    instance: str = Field(max_length=128, description="the reporting instance; equals the instance in the topic "
                          "and in its presence status")
    interval_s: float = Field(gt=0, le=3600, description="seconds until the next report; the gateway forgets "
                              "an instance that misses three in a row, or at once when its status goes offline")
    families: list[MetricFamily] = Field(max_length=MAX_FAMILIES, description="every family of the instance's "
                                         "registry at `ts`")
