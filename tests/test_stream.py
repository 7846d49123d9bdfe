"""The log streamed to disk during a flight (issue 14): the same files and figures as the
in-memory log, running statistics equal to the whole-log metrics, the native simulation
keeping no rows once taken, and the report's reading of a long log bounded."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from amtc import _core, flight
from amtc.flight.mcaplog import read_mcap_log
from amtc.flight.metrics import FlightLog, read_log_csv, summarize, write_log_csv
from amtc.flight.stream import FlightStats, read_log_for_report
from amtc.scenario import load_scenario
from amtc.schema import IX

#: Figures that are wall-clock times, not functions of the flight.
_WALL = {"wall_time_s", "real_time_factor"}


def _close(a: Any, b: Any, path: str = "") -> None:
    """Equal, floats to 1e-12 relative (sums accumulated in another order)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), path
        for k in a:
            if k not in _WALL:
                _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12), f"{path}: {a!r} != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def test_streamed_flight_writes_the_same_files_and_summary(tmp_path: Path, short_design: flight.Design) -> None:
    sc = load_scenario("hover-short")
    kept = flight.fly(sc, design_result=short_design, out_dir=tmp_path / "kept", report=False)
    streamed = flight.fly(sc, design_result=short_design, out_dir=tmp_path / "streamed", report=False, keep_log=False)
    assert streamed.log is None and kept.log is not None and len(kept.log) > 100
    # The CSV byte for byte; the MCAP message for message; the events alike.
    assert (tmp_path / "kept" / "log.csv").read_bytes() == (tmp_path / "streamed" / "log.csv").read_bytes()
    assert read_mcap_log(tmp_path / "kept" / "log.mcap") == read_mcap_log(tmp_path / "streamed" / "log.mcap")
    assert kept.events == streamed.events
    # The running statistics give the whole-log figures.
    _close(kept.summary, streamed.summary)
    # And the in-memory log is the one the CSV holds.
    back = read_log_csv(tmp_path / "kept" / "log.csv")
    assert np.array_equal(back.x, kept.log.x) and np.array_equal(back.t_s, kept.log.t_s)


def test_take_log_hands_over_every_row_once(short_design: flight.Design) -> None:
    sc = load_scenario("hover-short")
    cfg = flight.sim_config(sc, short_design, controller="amtc", seed=None)
    import json

    whole = _core.Simulation(json.dumps(cfg))
    whole.advance_to(1e9)
    taken = _core.Simulation(json.dumps(cfg))
    parts, t, done = [], 0.0, False
    while not done:
        t += 0.7
        done = taken.advance_to(t)
        parts.append(np.asarray(taken.take_log()))
        assert np.asarray(taken.log()).shape[0] == 0  # nothing kept
    assert np.array_equal(np.concatenate(parts), np.asarray(whole.log()), equal_nan=True)


def _synthetic_log(rng: np.random.Generator, n: int) -> FlightLog:
    labels = np.array(["hover", "hover~fwd20", "fwd20", "", "fwd20~fwd50"], dtype=object)
    # Mode runs of random lengths; saturation in runs; a few NaNs in the APM error.
    mode = labels[np.repeat(rng.integers(0, len(labels), size=n // 7 + 1), 7)[:n]]
    sat = np.repeat(rng.random((n // 5 + 1, 5)) < 0.3, 5, axis=0)[:n]
    apm = rng.random(n)
    apm[rng.random(n) < 0.2] = np.nan
    x = rng.normal(size=(n, 13)) * 10.0
    return FlightLog(
        t_s=np.arange(n) * 0.02 + 0.02 * rng.integers(0, 2),
        x=x, x_d=x + rng.normal(size=(n, 13)), u=rng.random((n, 5)), mode=mode.astype(str),
        task_id=np.repeat(np.arange(n // 40 + 1), 40)[:n], alpha=rng.random(n), saturated=sat,
        u_min=np.zeros(5), u_max=np.full(5, 2.0), apm_error=apm, u_cmd=rng.random((n, 5)),
    )


def _part(log: FlightLog, a: int, b: int) -> FlightLog:
    return FlightLog(t_s=log.t_s[a:b], x=log.x[a:b], x_d=log.x_d[a:b], u=log.u[a:b], mode=log.mode[a:b],
                     task_id=log.task_id[a:b], alpha=log.alpha[a:b], saturated=log.saturated[a:b],
                     u_min=log.u_min, u_max=log.u_max, apm_error=None if log.apm_error is None else log.apm_error[a:b],
                     u_cmd=None if log.u_cmd is None else log.u_cmd[a:b])


@pytest.mark.parametrize("seed", range(12))
def test_running_statistics_equal_the_whole_log_metrics(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 600))
    log = _synthetic_log(rng, n)
    modes = [{"x_trim": np.zeros(13).tolist(), "sigma": [0.0 if i in (IX["X"], IX["Y"], IX["PSI"]) else 0.05 for i in range(13)]}]
    stats = FlightStats(modes, log.u_min, log.u_max)
    cuts = sorted({0, n, *rng.integers(0, n, size=int(rng.integers(0, 8))).tolist()})
    for a, b in zip(cuts, cuts[1:]):
        stats.add(_part(log, a, b))
    names = ("hover", "fwd20", "fwd50")
    args: dict[str, Any] = dict(scenario="s", controller="c", tasks={"total": 1, "succeeded": 1, "failed": 0},
                                completed=True, wall_time_s=1.0, mode_names=names)
    _close(summarize(log, **args), stats.summarize(**args))
    # The pieces flight_summary adds.
    from amtc.flight.metrics import transition_position_error, transition_region_rms

    _close(transition_position_error(log), stats.in_transition_pos.result())
    _close(transition_region_rms(log, modes), stats.region.result()["rms"])
    assert stats.switches == int(np.count_nonzero(log.mode[1:] != log.mode[:-1]))
    finite = log.apm_error[np.isfinite(log.apm_error)]
    _close({"mean": float(np.mean(finite)), "max": float(np.max(finite))}, stats.apm_error())


def test_report_reading_of_a_long_log_is_bounded(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    log = _synthetic_log(rng, 1000)
    write_log_csv(log, tmp_path / "log.csv")
    same = read_log_for_report(tmp_path / "log.csv", 1000, max_rows=1000)
    assert np.array_equal(same.x, log.x)
    thin = read_log_for_report(tmp_path / "log.csv", 1000, max_rows=300)
    # Every 4th row and the last one (stride ⌈1000 / 300⌉ = 4).
    assert len(thin) == 251
    assert np.array_equal(thin.x[:-1], log.x[::4]) and np.array_equal(thin.x[-1], log.x[-1])


def test_streamed_mcap_only_flight_still_gets_its_report(tmp_path: Path, short_design: flight.Design) -> None:
    sc = load_scenario("hover-short")
    res = flight.fly(sc, design_result=short_design, out_dir=tmp_path, keep_log=False, log_format="mcap")
    assert res.log is None
    assert (tmp_path / "report.html").is_file() and (tmp_path / "log.mcap").is_file()
    assert not (tmp_path / "log.csv").exists() and not (tmp_path / flight.REPORT_SCRATCH_CSV).exists()
    assert len(read_mcap_log(tmp_path / "log.mcap")["/vehicle/state"]) > 100


def test_mcap_numeric_messages_are_the_json_encoders_text(tmp_path: Path) -> None:
    """The MCAP writer writes its numeric channels' JSON text directly; it is, byte for
    byte, what json.dumps gives for the message as a dict (NaN/inf as null)."""
    import json

    from amtc.flight import mcaplog
    from mcap.reader import make_reader

    rng = np.random.default_rng(5)
    log = _synthetic_log(rng, 60)
    log.x[3, 2] = np.inf
    log.x[4, 0] = np.nan
    log.x[5, 1] = -0.0
    ua = rng.random(60)
    ua[::7] = np.nan
    mcaplog.write_mcap_log(log, [], tmp_path / "l.mcap", unadapted_alpha=ua)
    cols = mcaplog._columns(log, ua)
    dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
    seen = 0
    with open(tmp_path / "l.mcap", "rb") as fh:
        for _s, ch, msg in make_reader(fh).iter_messages(log_time_order=False):
            if ch.topic not in mcaplog.CHANNELS:
                continue
            name, ccols = mcaplog.CHANNELS[ch.topic]
            k = int(np.searchsorted([mcaplog._ns(t) for t in cols["t_s"]], msg.log_time))
            d: dict[str, Any] = {"timestamp": mcaplog._stamp(msg.log_time)}
            for c in ccols:
                v = cols[c][k]
                d[c] = v if c in ("mode", "task_id") or c.startswith("sat_") else mcaplog._num(v)
            if name == "amtc.Alpha":
                d["alpha_unadapted"] = mcaplog._num(cols["alpha_unadapted"][k])
            assert msg.data == dumps(d).encode(), (ch.topic, k)
            seen += 1
    assert seen == 60 * len(mcaplog.CHANNELS)


def _repr_cases(rng: np.random.Generator) -> np.ndarray:
    """Floats of every kind: random bit patterns (subnormals, huge, tiny), the two
    notation boundaries, exact decimal ties at 15–17 digits (…212.25: the shortest
    digits could round either way), integers around 2^53, signed zeros."""
    special = [1e-5, 1e-4, 9.999999999999999e-5, 1e16, 9999999999999998.0, 1234567890123456.0, -0.0, 0.0, 1.0,
               0.1, 1 / 3, 2.0**53, 2.0**53 + 2, 5e-324, 1.7976931348623157e308, 987947971728212.25, 0.5, 1e22, 1e23]
    return np.concatenate([
        np.array(special),
        rng.integers(0, 2**64, size=100_000, dtype=np.uint64).view(np.float64),
        rng.normal(size=50_000) * 10.0 ** rng.integers(-20, 20, size=50_000),
        np.round(rng.normal(size=50_000) * 1e16) / 8,  # coarse values: decimal ties
        np.round(rng.normal(size=20_000) * 1e6) / 4,
        np.arange(20_000) * 0.002,
    ])


def test_native_float_text_is_python_repr() -> None:
    """The native log writers' float text is repr's (json.dumps's), value for value."""
    vals = _repr_cases(np.random.default_rng(11))
    got = _core.py_float_texts(vals).split(",")
    want = [repr(v) if math.isfinite(v) else "null" for v in vals.tolist()]
    bad = [(g, w) for g, w in zip(got, want) if g != w]
    assert len(got) == len(want) and bad == []
    # The exact ties are there (the value halfway between two shortest candidates, where
    # rounding up instead of to even gives another text), so the check can fail on them.
    from decimal import Decimal

    def is_tie(v: float) -> bool:
        shortest = repr(v).split("e")[0].lstrip("-").replace(".", "").strip("0")
        exact = Decimal(v).normalize().as_tuple().digits
        return len(exact) == len(shortest) + 1 and exact[-1] == 5

    assert sum(is_tie(v) for v in vals.tolist()[-90_000:-40_000]) > 100


def _csv_reference(log: FlightLog) -> str:
    """log.csv as the csv module writes it (the writer before issue 14, kept here)."""
    import csv
    import io

    from amtc.schema import LOG_COLUMNS

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(LOG_COLUMNS)
    f = lambda v: repr(float(v))  # noqa: E731
    apm = log.apm_error if log.apm_error is not None else np.full(len(log), np.nan)
    ucmd = log.u_cmd if log.u_cmd is not None else np.full((len(log), 5), np.nan)
    sat = log.saturated.astype(np.int8)
    for k in range(len(log)):
        w.writerow([f(log.t_s[k]), *map(f, log.x[k]), *map(f, log.x_d[k]), *map(f, log.u[k]), str(log.mode[k]),
                    f(log.alpha[k]), str(int(log.task_id[k])), *map(str, sat[k].tolist()), f(apm[k]), *map(f, ucmd[k])])
    return buf.getvalue()


def test_native_csv_is_the_csv_modules_bytes(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    log = _synthetic_log(rng, 400)
    vals = _repr_cases(rng)
    log.x[:, 0] = vals[:400]
    log.x[:, 1] = vals[-400:]
    log.x[7, 2], log.x[8, 2], log.x[9, 2] = np.nan, np.inf, -np.inf
    log.mode[3] = 'odd, "quoted" label'
    log.task_id[5] = -1
    write_log_csv(log, tmp_path / "a.csv")
    assert (tmp_path / "a.csv").read_text(encoding="utf-8") == _csv_reference(log)
    # Without the optional columns, too.
    bare = FlightLog(t_s=log.t_s, x=log.x, x_d=log.x_d, u=log.u, mode=log.mode, task_id=log.task_id,
                     alpha=log.alpha, saturated=log.saturated)
    write_log_csv(bare, tmp_path / "b.csv")
    assert (tmp_path / "b.csv").read_text(encoding="utf-8") == _csv_reference(bare)


def test_native_log_reading_is_the_python_reading(tmp_path: Path) -> None:
    """`read_log_csv` reads natively (`csv_read_log`): the same values, bit for bit, and
    labels as `float()` and the csv module give, at every stride (quoted labels with a
    comma and a line end, NaN, ±inf, extreme floats included); a file it does not take
    goes the Python way, with its error."""
    import dataclasses

    from amtc.errors import ConfigError
    from amtc.flight import metrics
    from amtc.schema import LOG_COLUMNS

    rng = np.random.default_rng(11)
    log = _synthetic_log(rng, 700)
    mode = log.mode.astype(object)
    mode[3], mode[4] = 'odd, "quoted" label', "two\nlines"
    log = dataclasses.replace(log, mode=mode)
    vals = _repr_cases(rng)
    log.x[:, 0] = vals[:700]
    log.x[:, 1] = vals[-700:]
    log.x[7, 2], log.x[8, 2], log.x[9, 2] = np.nan, np.inf, -np.inf
    write_log_csv(log, tmp_path / "a.csv")
    mi = LOG_COLUMNS.index("mode")
    for stride in (1, 2, 7, 699, 700, 1000):
        num, modes = _core.csv_read_log(str(tmp_path / "a.csv"), len(LOG_COLUMNS), mi, stride)
        ref, ref_modes = metrics._read_log_rows_py(tmp_path / "a.csv", LOG_COLUMNS, mi, stride)
        assert num.shape == ref.shape and np.array_equal(num.view(np.int64), ref.view(np.int64)), stride
        assert modes == ref_modes, stride
    back = read_log_csv(tmp_path / "a.csv")
    assert back.mode[3] == 'odd, "quoted" label' and back.mode[4] == "two\nlines"
    # Python's float() takes " 1.5" and "1_0"; Rust's parser does not: the Python way reads them.
    text = (tmp_path / "a.csv").read_text(encoding="utf-8").splitlines(keepends=True)
    row = text[1].split(",")
    row[1], row[2] = " 1.5", "1_0"
    (tmp_path / "b.csv").write_text(text[0] + ",".join(row) + "".join(text[2:]), encoding="utf-8")
    with pytest.raises(ValueError):
        _core.csv_read_log(str(tmp_path / "b.csv"), len(LOG_COLUMNS), mi, 1)
    b = read_log_csv(tmp_path / "b.csv")
    assert b.x[0, 0] == 1.5 and b.x[0, 1] == 10.0
    # A row that does not parse: the Python reader's error.
    row[1] = "abc"
    (tmp_path / "c.csv").write_text(text[0] + ",".join(row) + "".join(text[2:]), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"c\.csv: a row does not parse"):
        read_log_csv(tmp_path / "c.csv")


def test_unadapted_alpha_in_one_call_is_the_per_row_alpha(short_design: flight.Design) -> None:
    """`acm_alpha_rows` (one ACM parse per transition) gives `acm_alpha` row by row, NaN
    outside the transitions."""
    import json

    from amtc.flight import _unadapted_alpha

    log = _synthetic_log(np.random.default_rng(4), 500)
    # States between the trims of the modes (the speeds the transitions blend).
    log.x[:, IX["VX"]] = np.linspace(0.0, 50.0, len(log))
    ua = _unadapted_alpha(log, short_design)
    assert ua is not None
    texts = {"~".join(t["modes"]): json.dumps(t["acm"]) for t in short_design.transitions}
    ref = np.full(len(log), np.nan)
    for k, m in enumerate(log.mode.tolist()):
        if m in texts:
            ref[k] = _core.acm_alpha(texts[m], np.ascontiguousarray(log.x[k]))
    assert np.isfinite(ref).sum() > 50 and np.nanstd(ref) > 0.01
    assert np.array_equal(ua, ref, equal_nan=True)
