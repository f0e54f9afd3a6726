"""``mp3rl server`` with MLflow's basic authentication: where the admin password comes from and where it never goes,
the server's defaults by bind address, the one-line credential check of sweeps and reports, and (``full``) a real
authenticated server on PostgreSQL: 401 without credentials, a sweep and its report with them, and no trace of the
password in the MLflow store, Tune's folders, the checkpoints, the artifacts or any log.
"""

from __future__ import annotations

import base64
import http.server
import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
import urllib.error
import urllib.request
from pathlib import Path

import pytest
import yaml
from platform_helpers import sweep_doc

from mp3rl.platform import cli
from mp3rl.platform import tracking_server as ts

USER, PASSWORD = "alice", "correct-horse-battery-staple"


@pytest.fixture
def no_credentials(monkeypatch):
    for name in (ts.USERNAME_ENV, ts.PASSWORD_ENV, ts.ADMIN_PASSWORD_ENV, ts.ADMIN_USERNAME_ENV):
        monkeypatch.delenv(name, raising=False)


# ------------------------------------------------------------------------------------------- the admin password


def test_admin_password_from_file_else_environment(tmp_path, no_credentials, monkeypatch):
    with pytest.raises(ts.ServerError, match="MLFLOW_AUTH_ADMIN_PASSWORD or pass --admin-password-file"):
        ts.read_admin_password(None)
    monkeypatch.setenv(ts.ADMIN_PASSWORD_ENV, "from-the-environment")
    assert ts.read_admin_password(None) == "from-the-environment"
    file = tmp_path / "pw"
    file.write_text("  from-the-file  \nsecond line ignored\n")
    assert ts.read_admin_password(file) == "from-the-file"  # the file wins over the environment
    file.write_text("\n")
    with pytest.raises(ts.ServerError, match="--admin-password-file: .* is empty"):
        ts.read_admin_password(file)
    with pytest.raises(ts.ServerError, match="--admin-password-file: cannot read"):
        ts.read_admin_password(tmp_path / "missing")


def test_the_password_reaches_the_server_through_its_environment_only(tmp_path, no_credentials):
    auth = ts.ServerAuth(tmp_path / "auth", PASSWORD)
    env = auth.server_env()
    assert env[ts.ADMIN_PASSWORD_ENV] == PASSWORD and env[ts.ADMIN_USERNAME_ENV] == "admin"
    ini = Path(env["MLFLOW_AUTH_CONFIG_PATH"])
    assert PASSWORD not in ini.read_text() and "basic_auth.db" in ini.read_text()
    key = tmp_path / "auth" / "secret_key"
    assert stat.S_IMODE(key.stat().st_mode) == 0o600 and len(env["MLFLOW_FLASK_SERVER_SECRET_KEY"]) == 64
    assert auth.server_env()["MLFLOW_FLASK_SERVER_SECRET_KEY"] == env["MLFLOW_FLASK_SERVER_SECRET_KEY"]  # kept
    argv = ts.server_command("sqlite:///x.db", tmp_path / "a", auth=True)
    assert argv[-2:] == ["--app-name", "basic-auth"] and not any(PASSWORD in a for a in argv)
    assert "--app-name" not in ts.server_command("sqlite:///x.db", tmp_path / "a")
    # once the user store exists, later starts need no password (MLflow keeps the admin it created)
    with pytest.raises(ts.ServerError):
        ts.ServerAuth.for_server(tmp_path / "auth", None)
    (tmp_path / "auth" / "basic_auth.db").write_bytes(b"")
    assert ts.ServerAuth.for_server(tmp_path / "auth", None).admin_password is None


# --------------------------------------------------------------------------------- mp3rl server's defaults by host


@pytest.fixture
def served(monkeypatch):
    """``mp3rl server`` with :func:`serve` replaced by a recorder: nothing starts or binds."""
    calls: list[dict] = []
    monkeypatch.setattr(ts, "serve", lambda *a, **kw: calls.append({"args": a, **kw}) or 0)
    return calls


def test_server_authenticates_off_loopback_and_refuses_without_a_password(tmp_path, no_credentials, served, capsys):
    auth_dir = str(tmp_path / "auth")
    code = cli.main(["server", "--host", "192.0.2.1", "--auth-dir", auth_dir])  # TEST-NET-1: never bound here
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and served == [] and len(err) == 1
    assert "MLFLOW_AUTH_ADMIN_PASSWORD" in err[0] and "--insecure-no-auth" in err[0]
    pw = tmp_path / "pw"
    pw.write_text(PASSWORD + "\n")
    assert cli.main(["server", "--host", "192.0.2.1", "--auth-dir", auth_dir, "--admin-password-file", str(pw)]) == 0
    assert served[-1]["auth"].admin_password == PASSWORD
    out = capsys.readouterr()
    assert PASSWORD not in out.out + out.err


def test_server_on_loopback_stays_unauthenticated_and_insecure_no_auth_warns(no_credentials, served, capsys):
    assert cli.main(["server"]) == 0 and served[-1]["auth"] is None
    assert capsys.readouterr().err == ""
    assert cli.main(["server", "--host", "192.0.2.1", "--insecure-no-auth"]) == 0 and served[-1]["auth"] is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mp3rl server: warning: --insecure-no-auth: anyone who reaches")
    assert cli.main(["server", "--auth", "--insecure-no-auth"]) == 2


# ------------------------------------------------------------------------------------- the clients' credentials


@pytest.fixture(scope="module")
def fake_server():
    """A loopback HTTP server that answers like MLflow's basic-auth: 401 unless ``alice`` / :data:`PASSWORD`."""
    good = "Basic " + base64.b64encode(f"{USER}:{PASSWORD}".encode()).decode()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            ok = self.headers.get("Authorization") == good
            self.send_response(200 if ok else 401)
            self.end_headers()
            self.wfile.write(b'{"experiments": []}' if ok else b"You are not authenticated.")

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


def test_trial_processes_of_a_cluster_job_take_the_credentials_from_the_jobs_actor(ray_address, no_credentials):
    """On a cluster the trial processes do not inherit the driver's variables, and the job's runtime env is logged
    by Ray on every node: the driver publishes the credentials to a named actor of its job, and a trial process
    that lacks them takes them from it (here: a worker of the session's Ray, started before the variables were
    set, so it lacks them as a worker on another node would)."""
    import ray

    from mp3rl.platform import ray_cluster

    @ray.remote(num_cpus=0)
    def trial_process() -> tuple[bool, str | None, str | None]:
        before = os.environ.get(ts.PASSWORD_ENV)
        adopted = ray_cluster.adopt_credentials()
        assert before is None
        # taken out again: this worker may serve later tests of the session
        return adopted, os.environ.pop(ts.USERNAME_ENV, None), os.environ.pop(ts.PASSWORD_ENV, None)

    assert ray.get(trial_process.remote())[0] is False  # no actor: nothing to take
    ray_cluster._publish_credentials({ts.USERNAME_ENV: USER, ts.PASSWORD_ENV: PASSWORD})
    try:
        assert ray.get(trial_process.remote()) == (True, USER, PASSWORD)
    finally:
        ray.kill(ray_cluster._credentials_holder)
        ray_cluster._credentials_holder = None


def test_credentials_problem_names_the_variable(fake_server, no_credentials, monkeypatch):
    assert ts.credentials_problem("sqlite:///mlflow.db") is None  # no server: nothing to check
    assert ts.credentials_problem(fake_server) == (
        f"the tracking server {fake_server} requires authentication: set MLFLOW_TRACKING_USERNAME and "
        "MLFLOW_TRACKING_PASSWORD"
    )
    monkeypatch.setenv(ts.USERNAME_ENV, USER)
    assert ts.credentials_problem(fake_server).startswith("MLFLOW_TRACKING_PASSWORD is not set")
    monkeypatch.setenv(ts.PASSWORD_ENV, "wrong")
    assert ts.credentials_problem(fake_server) == (
        f"MLFLOW_TRACKING_USERNAME / MLFLOW_TRACKING_PASSWORD: the tracking server {fake_server} rejects user 'alice'"
    )
    monkeypatch.setenv(ts.PASSWORD_ENV, PASSWORD)
    assert ts.credentials_problem(fake_server) is None
    assert ts.credentials_env() == {ts.USERNAME_ENV: USER, ts.PASSWORD_ENV: PASSWORD}


def test_sweep_and_report_stop_in_one_line_before_any_compute(fake_server, tmp_path, no_credentials, capsys):
    doc = {**sweep_doc("auth-refused", [{"algorithm": "test-linear"}]), "tracking_uri": fake_server}
    doc["storage_path"] = str(tmp_path / "runs")
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    assert cli.main(["sweep", str(tmp_path / "s.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tracking_uri: the tracking server" in err[0] and "MLFLOW_TRACKING_USERNAME" in err[0]
    assert not (tmp_path / "runs").exists()  # nothing ran, nothing written
    assert cli.main(["report", "auth-refused", "--tracking-uri", fake_server, "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "MLFLOW_TRACKING_PASSWORD" in err[0] and not (tmp_path / "rep").exists()


# ------------------------------------------------------------------------- a real authenticated server (full)


def _status(url: str, auth: tuple[str, str] | None = None) -> int:
    request = urllib.request.Request(url)
    if auth:
        request.add_header("Authorization", "Basic " + base64.b64encode(":".join(auth).encode()).decode())
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status
    except urllib.error.HTTPError as err:
        return err.code


def _start_ray_head(temp_dir: Path, env: dict[str, str]) -> str:
    """Start a Ray head node (``ray start --head``) in ``temp_dir`` with ``env``; returns its address."""
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    ray_exe = str(Path(sys.executable).parent / "ray")
    args = [ray_exe, "start", "--head", f"--port={port}", f"--temp-dir={temp_dir}", "--num-cpus=2"]
    args += ["--include-dashboard=false", "--disable-usage-stats"]
    started = subprocess.run(args, env=env, check=True, capture_output=True, text=True, timeout=120)
    # the address it advertises (the node's IP, which a driver on this machine must use too)
    match = re.search(r"--address='([^']+)'", started.stdout + started.stderr)
    assert match, started.stdout + started.stderr
    return match.group(1)


def _stop_ray_head(temp_dir: Path) -> None:
    """Kill the processes of the head :func:`_start_ray_head` started (not ``ray stop``, which stops every Ray
    instance of this user, the test session's included)."""
    import psutil

    for proc in psutil.process_iter(["cmdline"]):
        if str(temp_dir) in " ".join(proc.info.get("cmdline") or []):
            try:
                proc.kill()
            except psutil.NoSuchProcess:
                pass


def _files_holding(roots: list[Path], needles: list[bytes]) -> list[str]:
    hits = []
    for root in roots:
        for path in [root] if root.is_file() else root.rglob("*"):
            if path.is_file() and not path.is_symlink():
                try:
                    data = path.read_bytes()
                except OSError:
                    continue
                hits += [f"{path}: {n!r}" for n in needles if n in data]
    return hits


@pytest.mark.full  # PostgreSQL, an authenticated MLflow server (~1 min to start), a sweep under Ray, a report
@pytest.mark.parametrize("on_cluster", [False, True], ids=["local-ray", "cluster"])
def test_authenticated_server_sweep_report_and_no_credential_anywhere(tmp_path, no_credentials, on_cluster):
    """``cluster``: the sweep joins a Ray head started without the credentials (as a node the sweep did not start),
    so its trials must take them from the job (:func:`mp3rl.platform.ray_cluster.adopt_credentials`)."""
    pytest.importorskip("psycopg2", reason="pip install -e '.[server]'")
    admin_password = "admin-" + os.urandom(12).hex()
    password = "trial-" + os.urandom(12).hex()  # a user's, distinct from the admin's: both must stay secret
    needles = [p.encode() for p in (admin_password, password)]
    needles.append(base64.b64encode(f"admin:{admin_password}".encode()))
    ray_tmp = Path(tempfile.mkdtemp(prefix="r", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    with ts.throwaway_postgres() as db:
        auth = ts.ServerAuth(tmp_path / "auth", admin_password)
        with ts.TrackingServer(db.uri, tmp_path / "artifacts", auth=auth, log_path=tmp_path / "server.log") as srv:
            search = f"{srv.uri}/api/2.0/mlflow/experiments/search?max_results=1"
            assert _status(search) == 401
            assert _status(f"{srv.uri}/api/2.0/mlflow-artifacts/artifacts/0") == 401  # the artifact proxy too
            assert _status(search, ("admin", "wrong-password-123")) == 401
            assert _status(search, ("admin", admin_password)) == 200
            # a user for the sweep, created by the admin through MLflow's own API
            create = urllib.request.Request(
                f"{srv.uri}/api/2.0/mlflow/users/create",
                data=f'{{"username": "{USER}", "password": "{password}"}}'.encode(),
                headers={
                    "Content-Type": "application/json",
                    "Authorization": "Basic " + base64.b64encode(f"admin:{admin_password}".encode()).decode(),
                },
            )
            assert urllib.request.urlopen(create, timeout=30).status == 200
            doc = {**sweep_doc("auth-sweep", [{"algorithm": "test-linear"}], seeds=2), "tracking_uri": srv.uri}
            doc["storage_path"] = str(tmp_path / "runs")
            doc["evaluation"]["video"] = False
            (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
            env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
            if on_cluster:
                env["RAY_AUTH_MODE"] = "disabled"  # the head and the driver alike (Ray's own auth is not the subject)
                env["RAY_ADDRESS"] = _start_ray_head(ray_tmp, env)
            env.update({ts.USERNAME_ENV: USER, ts.PASSWORD_ENV: password, "RAY_TMPDIR": str(ray_tmp)})
            exe = str(Path(sys.executable).parent / "mp3rl")
            try:
                sweep = subprocess.run(
                    [exe, "sweep", str(tmp_path / "s.yaml")], env=env, capture_output=True, text=True, timeout=900
                )
            finally:
                if on_cluster:
                    _stop_ray_head(ray_tmp)
            (tmp_path / "sweep.log").write_text(sweep.stdout + sweep.stderr)
            assert sweep.returncode == 0, sweep.stderr[-3000:]
            report = subprocess.run(
                [exe, "report", "auth-sweep", "--tracking-uri", srv.uri, "--out", str(tmp_path / "rep")],
                env=env,
                capture_output=True,
                text=True,
                timeout=600,
            )
            (tmp_path / "report.log").write_text(report.stdout + report.stderr)
            assert report.returncode == 0, report.stderr[-3000:]
            assert "auth-sweep" in (tmp_path / "rep" / "index.html").read_text()
            no_creds = {k: v for k, v in env.items() if k not in (ts.USERNAME_ENV, ts.PASSWORD_ENV)}
            refused = subprocess.run(
                [exe, "report", "auth-sweep", "--tracking-uri", srv.uri, "--out", str(tmp_path / "rep2")],
                env=no_creds,
                capture_output=True,
                text=True,
                timeout=300,
            )
            assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
            assert "MLFLOW_TRACKING_USERNAME" in refused.stderr
        # every place a run, a trial or a process writes to: the store, Tune, checkpoints, artifacts, the logs
        roots = [db.data, db.log, tmp_path / "runs", tmp_path / "artifacts", tmp_path / "server.log", ray_tmp]
        roots += [tmp_path / "sweep.log", tmp_path / "report.log", tmp_path / "rep", tmp_path / "auth"]
        hits = _files_holding(roots, needles)
        assert not hits, f"credentials found: {hits}"
        checkpoints = list((tmp_path / "runs").rglob("trial_state.pt"))
        assert checkpoints, "the sweep wrote no checkpoint to search"
        print(f"401 without credentials; sweep + report with them; {len(checkpoints)} checkpoints, no credential in")
    shutil.rmtree(ray_tmp, ignore_errors=True)
