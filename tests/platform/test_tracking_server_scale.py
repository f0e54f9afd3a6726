"""``mp3rl server`` sized to its machine: the default number of workers, the connection pool that goes with them,
``--workers`` on the command line, and ``mp3rl bench tracking``'s load part. ``full``: a real server on PostgreSQL
whose workers carry the pool settings, and 64 simulated trials against it without an error (the collapse a
one-worker server with MLflow's default pool showed: 400 "QueuePool limit ... reached" after 30 s).
"""

from __future__ import annotations

import os
import re

import pytest

from mp3rl.platform import cli
from mp3rl.platform import tracking_server as ts
from mp3rl.platform.bench import tracking as bench

GIB = 2**30


def test_default_workers_follow_the_cores_unless_memory_is_short():
    assert ts.default_workers(cpus=2, memory_bytes=13 * GIB) == 2
    assert ts.default_workers(cpus=16, memory_bytes=64 * GIB) == ts.MAX_DEFAULT_WORKERS == 8
    # half the available memory holds 3 workers of WORKER_MEMORY_BYTES: 3, not 16
    assert ts.default_workers(cpus=16, memory_bytes=2 * 3 * ts.WORKER_MEMORY_BYTES + 1) == 3
    assert ts.default_workers(cpus=4, memory_bytes=100 * 2**20) == 1  # never none
    assert ts.default_workers(cpus=1, memory_bytes=64 * GIB) == 1


def test_the_pool_of_each_worker_holds_every_request_it_runs_at_once():
    sizing = ts.ServerSizing.for_machine(3)
    assert sizing.workers == 3 and sizing.chosen == "--workers"
    assert sizing.pool_size == ts.THREADS_PER_WORKER and sizing.max_overflow > 0  # 0 would not reach SQLAlchemy
    assert sizing.env() == {"MLFLOW_SQLALCHEMYSTORE_POOL_SIZE": "40", "MLFLOW_SQLALCHEMYSTORE_MAX_OVERFLOW": "10"}
    assert sizing.database_connections == 150 and sizing.postgres_connections == 150 + ts.READER_CONNECTIONS
    assert ts.ServerSizing.for_machine(1).postgres_connections == 100  # PostgreSQL's default at least
    auto = ts.ServerSizing.for_machine()
    assert auto.workers == ts.default_workers() and "CPU cores" in auto.chosen
    assert re.search(r"^\d+ workers? \(default for \d+ CPU cores and [\d.]+ GiB available memory\)", auto.describe())
    with pytest.raises(ts.ServerError, match="--workers: expected at least 1"):
        ts.ServerSizing.for_machine(0)
    argv = ts.server_command("sqlite:///x.db", "/tmp/a", workers=3)
    assert argv[argv.index("--workers") + 1] == "3"
    # uvicorn's supervisor would kill a worker busy for 5 s: it gets WORKER_HEALTHCHECK_S; one worker has no supervisor
    assert argv[argv.index("--uvicorn-opts") + 1] == f"--timeout-worker-healthcheck {ts.WORKER_HEALTHCHECK_S}"
    assert "--uvicorn-opts" not in ts.server_command("sqlite:///x.db", "/tmp/a", workers=1)


def test_server_cli_passes_workers_and_refuses_a_bad_count(monkeypatch, capsys):
    calls: list[dict] = []
    monkeypatch.setattr(ts, "serve", lambda *a, **kw: calls.append(kw) or 0)
    assert cli.main(["server", "--workers", "3"]) == 0 and calls[-1]["workers"] == 3
    assert cli.main(["server"]) == 0 and calls[-1]["workers"] is None  # the machine's default, chosen by serve
    assert cli.main(["server", "--workers", "0"]) == 2 and len(calls) == 2
    assert "--workers: expected at least 1 worker, got 0" in capsys.readouterr().err


def test_bench_load_writes_every_simulated_trial_and_prints_its_row(tmp_path, capsys):
    """Two simulated trials against a SQLite store (no server): the row, its figures, everything in the store."""
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    code = bench.main(
        ["--tracking-uri", uri, "--trials", "2", "--iteration-s", "0.05", "--duration-s", "2"]
        + ["--checkpoint-every", "5", "--checkpoint-kb", "4", "--skip", "delay,report", "--out", str(tmp_path / "o")]
        + ["--page", str(tmp_path / "page.md")]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    row = next(line for line in out.splitlines() if re.match(r"^\s+2\s+[\d.]+\s+\d+\s", line))  # the table row
    assert row.rstrip().endswith("yes"), out  # every write is in the store
    figures = dict(re.findall(r"^FIGURE (tracking\.load\.t2\.\S+) (\S+) ", out, re.M))
    assert float(figures["tracking.load.t2.failed_calls"]) == 0 and float(figures["tracking.load.t2.all_written"])
    assert float(figures["tracking.load.t2.calls_per_s"]) > 0
    page = (tmp_path / "page.md").read_text()
    assert re.search(
        r"^\| 2 \| background \| \d+ \| [\d.]+ \| .* \| 0 \| 0 \| \d+ \| .* \| yes \| \d+ \|$", page, re.M
    ), page


def test_bench_page_rewrites_the_measured_parts_and_keeps_the_others(tmp_path):
    page = tmp_path / "bench.md"
    bench.update_page(page, {"load": "## Load\n\n| 8 | first |"})
    first = page.read_text()
    assert first.startswith(bench.PAGE_HEADER) and "| 8 | first |" in first and "_not measured yet_" in first
    bench.update_page(page, {"delay": "## Delay\n\nratio 0.99"})
    second = page.read_text()
    assert "| 8 | first |" in second and "ratio 0.99" in second  # the load section is kept
    bench.update_page(page, {"load": "## Load\n\n| 64 | second |"})
    third = page.read_text()
    assert "| 8 | first |" not in third and "| 64 | second |" in third and "ratio 0.99" in third
    assert third.index("Load") < third.index("Delay") < third.index("## report")  # fixed order


def test_bench_report_reads_a_synthetic_store_from_disk_and_sizes_the_full_one(tmp_path):
    """The report part on a tiny store: every run and point loaded, both timings taken after the store's pages were
    dropped from the page cache, and the section's estimate of the full store scaled from this one's bytes."""
    r = bench.run_report(tmp_path, runs=16, iterations=5, full_share=0.25, reps=50)
    assert r["runs"] == 16 and r["full_runs"] == 4 and r["points"] == 4 * 5 * 43 + 12 * 5
    assert r["report_s"] > 0 and r["load_s"] > 0
    if r["cached_after_eviction"] is not None:  # fincore present: the eviction worked
        assert r["cached_after_eviction"] < r["bytes"] / 2
    section = bench.report_section([r])
    need = r["bytes"] / r["points"] * 8000 * 5 * 43 / 2**30
    assert f"would take about {need:.0f} GiB" in section and "cold page cache" in section
    assert f"| 16 | 4 | {r['points']:,} |" in section
    assert (tmp_path / "report").is_dir()
    again = bench.run_report(tmp_path, runs=16, iterations=5, full_share=1.0, reps=50)  # a second store, one process
    assert again["points"] == 16 * 5 * 43 and again["uri"] != r["uri"]
    assert "| 16 | 16 |" in bench.report_section([r, again])


def test_bench_refuses_bad_arguments_naming_the_field(capsys):
    assert bench.main(["--workers", "0", "--skip", "delay,report"]) == 2
    assert "--workers: expected >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench.main(["--report-full-share", "0.5,2", "--skip", "load,delay"])
    err = capsys.readouterr().err
    assert "--report-full-share" in err and "shares within 0..1" in err
    assert bench.main(["--tracking-uri", "http://192.0.2.1:5000"]) == 2
    assert "not a loopback address" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------ PostgreSQL


@pytest.fixture(scope="module")
def sized_server(tmp_path_factory):
    """PostgreSQL and ``mlflow server`` as ``mp3rl server`` starts them on this machine (default sizing)."""
    try:
        ts.postgres_bin_dir()
        import psycopg2  # noqa: F401
    except Exception as err:  # the test cannot run here: say why (it is never silently green)
        pytest.fail(f"needs `apt-get install -y postgresql` and `pip install 'mp3rl[server]'`: {err}")
    sizing = ts.ServerSizing.for_machine()
    with ts.throwaway_postgres(max_connections=sizing.postgres_connections) as database:
        folder = tmp_path_factory.mktemp("scale")
        with ts.TrackingServer(database.uri, folder / "artifacts", sizing=sizing) as server:
            yield server


@pytest.mark.full
def test_server_workers_carry_the_pool_settings(sized_server):
    import psutil

    root = psutil.Process(sized_server.proc.pid)
    envs = [p.environ() for p in [root, *root.children(recursive=True)] if "python" in p.name().lower()]
    pooled = [e for e in envs if e.get(ts.POOL_SIZE_ENV) == str(ts.THREADS_PER_WORKER)]
    assert pooled and all(e.get(ts.MAX_OVERFLOW_ENV) == str(ts.POOL_OVERFLOW) for e in pooled)
    cmdline = root.cmdline()
    assert cmdline[cmdline.index("--workers") + 1] == str(sized_server.sizing.workers)


@pytest.fixture(scope="module")
def load_64(sized_server):
    """The platform's write pattern of 64 trials (run creation burst, 40 metrics per 1 s iteration, checkpoint
    tags, final upload) for 20 s against the server: the benchmark's row."""
    before = os.environ.get("MLFLOW_HTTP_POOL_MAXSIZE")
    os.environ["MLFLOW_HTTP_POOL_MAXSIZE"] = "200"  # one process holds all 64 trials' connections here
    try:
        row = bench.run_load(
            sized_server.uri,
            trials=64,
            iteration_s=1.0,
            iterations=600,
            duration_s=20.0,
            grace_s=300.0,
            eval_every=1,
            checkpoint_every=10,
            checkpoint_kb=64,
        )
    finally:
        if before is None:
            os.environ.pop("MLFLOW_HTTP_POOL_MAXSIZE")
        else:
            os.environ["MLFLOW_HTTP_POOL_MAXSIZE"] = before
    summary = {k: row[k] for k in ("calls", "calls_per_s", "p50_s", "p99_s", "failed_attempts", "errors", "missing")}
    return row, {**summary, "load": os.getloadavg()[0]}


@pytest.mark.full
def test_64_simulated_trials_without_an_error(load_64):
    """The collapse of a one-worker server with MLflow's default pool is gone: no failed call or trial, every write
    in the store."""
    row, summary = load_64
    assert row["failed_attempts"] == 0 and row["failed_trials"] == 0 and row["unfinished"] == 0, summary
    assert row["all_written"], summary


@pytest.mark.full
def test_64_simulated_trials_p99_within_5_s(load_64):
    """The latency goal on a 2-core machine. It needs the machine's cores for the server: under other work (a load
    average far above the cores) the server's share of them, and with it the latency, is the other work's."""
    row, summary = load_64
    assert row["p99_s"] <= 5.0, summary
