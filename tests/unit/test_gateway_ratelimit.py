"""The per-client token bucket on game requests, and how a limit is written."""

from __future__ import annotations

import pytest

from pegtwin.gateway.ratelimit import RateLimit, RateLimiter, parse_rate_limit, retry_after_header


def test_a_burst_goes_through_then_one_request_per_token() -> None:
    lim = RateLimiter(RateLimit(rate=5.0, burst=10))
    assert [lim.take("a", 0.0) for _ in range(10)] == [None] * 10
    wait = lim.take("a", 0.0)
    assert wait == pytest.approx(0.2)
    assert lim.take("a", 0.1) == pytest.approx(0.1)  # half a token back: half the wait left
    assert lim.take("a", 0.2) is None  # one token back after 1/rate seconds
    assert lim.take("a", 0.2) is not None
    assert lim.limited == 3


def test_clients_have_their_own_buckets_and_an_idle_one_refills_to_the_burst_only() -> None:
    lim = RateLimiter(RateLimit(rate=1.0, burst=2))
    assert lim.take("a", 0.0) is None and lim.take("a", 0.0) is None and lim.take("a", 0.0) is not None
    assert lim.take("b", 0.0) is None  # another client is not held back by a
    assert [lim.take("a", 1000.0) for _ in range(3)][:2] == [None, None]  # refilled, but only to the burst
    assert lim.take("a", 1000.0) is not None


def test_the_table_of_clients_is_bounded() -> None:
    lim = RateLimiter(RateLimit(rate=1.0, burst=1), max_clients=100)
    for i in range(1000):
        lim.take(f"10.0.{i // 256}.{i % 256}", 0.0)
    assert lim.clients == 100


@pytest.mark.parametrize(("spec", "rate", "burst"), [
    ("5/s", 5.0, 10), ("300/min", 5.0, 10), ("3600/h", 1.0, 10), ("50/s", 50.0, 50), (" 2 / sec ", 2.0, 10),
])
def test_parse_rate_limit(spec: str, rate: float, burst: int) -> None:
    assert parse_rate_limit(spec) == RateLimit(rate, burst)


def test_parse_rate_limit_off_explicit_burst_and_errors() -> None:
    assert parse_rate_limit("off") is None
    assert parse_rate_limit("5/s", 3) == RateLimit(5.0, 3)
    for bad in ("5", "five/s", "5/fortnight", "-1/s", "5/s/s", ""):
        with pytest.raises(ValueError, match="rate limit must"):
            parse_rate_limit(bad)
    with pytest.raises(ValueError, match="burst"):
        parse_rate_limit("5/s", 0)


def test_retry_after_is_whole_seconds_rounded_up() -> None:
    assert [retry_after_header(w) for w in (0.01, 0.2, 1.0, 1.01, 7.5)] == ["1", "1", "1", "2", "8"]
