"""A JupyterLab server for the browser tests: on 127.0.0.1, a free port, a token, a temporary root.

:class:`LabServer` copies the notebooks it is given into a fresh root folder and starts
``python -m jupyterlab`` there with its own (temporary) settings, workspaces, runtime and data
folders, so a user's Jupyter set-up changes nothing. The kernels it starts see what ``make lab``'s
kernels see, plus FAST mode and temporary figure and study folders:

* ``ENDOLAB_FAST=1``, ``ENDOLAB_FIGURES_DIR`` and ``ENDOLAB_STUDIES_DIR`` (fresh folders), as in
  ``make test``;
* no ``MPLBACKEND`` and no ``PYVISTA_OFF_SCREEN`` (the headless targets' settings, which would turn
  off inline figures), so matplotlib uses the kernel's inline backend as in a user's JupyterLab.

:meth:`LabServer.kernel_state` reads a notebook's kernel execution state from the REST API
(``/api/sessions``), the server's own account of the kernel's ``status`` messages.
:meth:`LabServer.stop` stops the server (SIGTERM: it shuts its kernels down; SIGKILL after a grace
period; the kernels also exit when their parent does, ``JPY_PARENT_PID``) and removes its folder. Use it
as a context manager.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

# JupyterLab user settings written before start: no news or update check (no network here, and no
# pop-up over the notebook), and every cell kept in the DOM (no windowing), so the tests see them all.
SETTINGS = {
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings": {
        "fetchNews": "false",
        "checkForUpdates": False,
    },
    "@jupyterlab/notebook-extension/tracker.jupyterlab-settings": {"windowingMode": "none"},
}

HEADLESS_ONLY = ("MPLBACKEND", "PYVISTA_OFF_SCREEN")  # the headless targets' variables, dropped here


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (the server is started with ``--port-retries=0``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LabServer:
    """JupyterLab on 127.0.0.1 over a temporary copy of ``notebooks``.

    Parameters
    ----------
    notebooks : sequence of Path
        Notebook files copied into the server's root folder (by name).
    start_timeout_s : float
        How long to wait for ``/api/status`` to answer, s.
    """

    def __init__(self, notebooks, *, start_timeout_s: float = 90.0):
        self.base = Path(tempfile.mkdtemp(prefix="endolab-lab-"))
        self.root = self.base / "root"
        self.root.mkdir()
        for nb in notebooks:
            shutil.copy2(nb, self.root / Path(nb).name)
        self.port = free_port()
        self.token = secrets.token_hex(16)
        self.url = f"http://127.0.0.1:{self.port}"
        self.log_path = self.base / "jupyterlab.log"
        self._start_timeout_s = start_timeout_s
        self._proc: subprocess.Popen | None = None

    def __enter__(self) -> LabServer:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _env(self) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if k not in HEADLESS_ONLY}
        for name in ("config", "data", "runtime", "figures", "studies"):
            (self.base / name).mkdir()
        env.update(
            ENDOLAB_FAST="1",
            ENDOLAB_FIGURES_DIR=str(self.base / "figures"),
            ENDOLAB_STUDIES_DIR=str(self.base / "studies"),
            JUPYTER_CONFIG_DIR=str(self.base / "config"),
            JUPYTER_DATA_DIR=str(self.base / "data"),
            JUPYTER_RUNTIME_DIR=str(self.base / "runtime"),
        )
        return env

    def _argv(self) -> list[str]:
        settings = self.base / "settings"
        for rel, values in SETTINGS.items():
            (settings / rel).parent.mkdir(parents=True, exist_ok=True)
            (settings / rel).write_text(json.dumps(values))
        argv = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1"]
        argv += [f"--ServerApp.port={self.port}", "--ServerApp.port_retries=0"]
        argv += [f"--IdentityProvider.token={self.token}", f"--ServerApp.root_dir={self.root}"]
        argv += [f"--LabApp.user_settings_dir={settings}", f"--LabApp.workspaces_dir={self.base / 'ws'}"]
        if os.geteuid() == 0:
            argv.append("--allow-root")
        return argv

    def start(self) -> None:
        """Start the server and wait until its REST API answers; raise with its log if it does not."""
        with open(self.log_path, "wb") as log:
            self._proc = subprocess.Popen(
                self._argv(),
                env=self._env(),
                cwd=self.root,
                stdin=subprocess.DEVNULL,  # a SIGINT's "shut down? (y/[n])" reads no terminal
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        try:
            self._wait_ready()
        except BaseException:
            self.stop()
            raise

    def _wait_ready(self) -> None:
        deadline = time.monotonic() + self._start_timeout_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                raise RuntimeError(f"JupyterLab exited with {self._proc.returncode}:\n{self.log()}")
            try:
                self.api("status")
                return
            except (urllib.error.URLError, ConnectionError):
                time.sleep(0.2)  # polling the REST API until it answers, bounded by the deadline
        raise RuntimeError(f"JupyterLab did not answer within {self._start_timeout_s:.0f} s:\n{self.log()}")

    def api(self, path: str):
        """GET ``/api/<path>`` with the token; the decoded JSON."""
        request = urllib.request.Request(
            f"{self.url}/api/{path}", headers={"Authorization": f"token {self.token}"}
        )
        with urllib.request.urlopen(request, timeout=10) as reply:
            return json.loads(reply.read())

    def lab_url(self, notebook: str) -> str:
        """The address that opens ``notebook`` (a name in the root folder) in JupyterLab."""
        return f"{self.url}/lab/tree/{notebook}?reset&token={self.token}"

    def kernel_state(self, notebook: str) -> str | None:
        """The execution state (``idle``, ``busy``, ``starting`` ...) of the kernel of ``notebook``.

        None while the notebook has no session yet.
        """
        for session in self.api("sessions"):
            if session.get("path") == notebook and session.get("kernel"):
                return session["kernel"]["execution_state"]
        return None

    def log(self) -> str:
        """The server's output so far."""
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def stop(self, grace_s: float = 20.0) -> None:
        """Stop the server (SIGTERM, then SIGKILL after ``grace_s``) and delete its folder."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.send_signal(signal.SIGTERM)
            try:
                self._proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        shutil.rmtree(self.base, ignore_errors=True)
