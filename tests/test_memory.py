"""Memory that must not grow with a run's length (issue 13, the soaks' "no drift"): what a long
run keeps per step or per message stays within a fixed bound (``_math.quat_of``'s test is in
test_cooperation.py)."""

from __future__ import annotations

from opspace.cooperation.bus import MAX_LATENCY_SAMPLES, BusStats
from opspace.soak import rss_mb


def test_bus_latencies_keep_constant_memory():
    """100 000 delivered messages' latencies after an endpoint's first leave the resident memory
    within 0.5 MB (kept in a list of Python floats, as before, they grew it ~4 MB: ~40 B a
    message, 0.1 MB a simulated minute of the 20 Hz carry soak), and all of them are kept, in
    order (below MAX_LATENCY_SAMPLES); a merged record holds both endpoints' and keeps on
    sampling."""
    n = 100_000
    assert n < MAX_LATENCY_SAMPLES
    s = BusStats()
    s.add_latency(0.0)  # its buffer, written whole
    before = rss_mb()
    for x in range(1, n + 1):
        s.add_latency(0.5 * x)
    grown = rss_mb() - before
    assert grown < 0.5, f"{grown:.2f} MB"
    kept = s.latencies_ms
    assert kept == [0.5 * x for x in range(n + 1)] and s.latency_stride == 1
    m = s.merge(BusStats(latencies_ms=[7.0, 8.0]))
    assert m.latencies_ms == kept + [7.0, 8.0]
    m.add_latency(9.0)
    assert m.latencies_ms[-3:] == [7.0, 8.0, 9.0]
