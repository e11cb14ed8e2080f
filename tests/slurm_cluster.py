"""A real single-node SLURM cluster for the tests: munged, slurmctld and slurmd on this machine.

Debian's ``munge``, ``slurmctld``, ``slurmd`` and ``slurm-client`` (22.05; ``make setup`` installs
them as root) run as root under a temporary folder, on free ports, with no cgroups
(``proctrack/linuxproc``, ``task/none``) and no accounting database: slurmctld writes one line per
finished job to ``jobcomp.txt`` (``jobcomp/filetxt``), which is what the tests read back. The
clients (``sbatch``, ``squeue``, ``scancel``, and submitit, which calls them) find the cluster
through ``SLURM_CONF``. Every daemon is a child of the test process, started in the foreground
and stopped by its PID, on failure too.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

DAEMONS = ("munged", "slurmctld", "slurmd")
CLIENTS = ("sbatch", "sinfo", "squeue", "scancel")
PARTITION = "test"


def missing_reason() -> str:
    """Why this machine cannot run the cluster ('' when it can)."""
    if os.geteuid() != 0:
        return "the SLURM cluster tests start munged, slurmctld and slurmd as root; run them as root"
    absent = [name for name in (*DAEMONS, *CLIENTS) if shutil.which(name) is None]
    if absent:
        return (
            f"{', '.join(absent)} not installed; `make setup` as root installs Debian's munge slurmctld slurmd "
            "slurm-client"
        )
    return ""


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _memory_mb() -> int:
    """The node's memory for slurm.conf, below what slurmd measures (more would drain the node)."""
    with open("/proc/meminfo") as fh:
        total_kb = int(fh.readline().split()[1])
    return total_kb // 1024 * 9 // 10


def slurm_conf(root: Path, node: str, cpus: int) -> str:
    """A minimal slurm.conf: one node (this machine), one partition, everything under ``root``."""
    return f"""\
ClusterName=imitcli-test
SlurmctldHost={node}(127.0.0.1)
SlurmctldPort={_free_port()}
SlurmdPort={_free_port()}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={root}/munge.socket
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldLogFile={root}/slurmctld.log
SlurmdLogFile={root}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/builtin
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc={root}/jobcomp.txt
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
ReturnToService=2
KillWait=1
MinJobAge=600
NodeName={node} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={_memory_mb()} State=UNKNOWN
PartitionName={PARTITION} Nodes={node} Default=YES MaxTime=INFINITE State=UP
"""


@dataclass
class SlurmCluster:
    """A running cluster: its folder, config and daemons."""

    root: Path
    node: str
    partition: str = PARTITION
    daemons: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)

    @property
    def conf(self) -> Path:
        return self.root / "slurm.conf"

    def env(self, **extra: str) -> dict[str, str]:
        """The environment of a client of this cluster."""
        return dict(os.environ, SLURM_CONF=str(self.conf), **extra)

    def client(self, *args: str, timeout: float = 20) -> str:
        """Run a SLURM client command and return its stdout."""
        done = subprocess.run(args, env=self.env(), capture_output=True, text=True, timeout=timeout, check=True)
        return done.stdout

    def node_state(self) -> str:
        try:
            return self.client("sinfo", "-h", "-N", "-n", self.node, "-o", "%T").strip()
        except subprocess.CalledProcessError:
            return "unreachable"

    def queue(self) -> list[str]:
        """The ids of the jobs slurmctld still holds as pending or running (array tasks as A_i)."""
        return self.client("squeue", "-h", "-r", "-o", "%i").split()

    def completed(self) -> list[dict[str, str]]:
        """One record per finished job (array task), as slurmctld wrote it to jobcomp.txt."""
        path = self.root / "jobcomp.txt"
        if not path.exists():
            return []
        return [dict(kv.split("=", 1) for kv in line.split() if "=" in kv) for line in path.read_text().splitlines()]

    def logs(self) -> str:
        """The tail of every daemon's log, for a failure message."""
        parts = []
        for name in ("munged", "slurmctld", "slurmd"):
            path = self.root / f"{name}.log"
            text = path.read_text(errors="replace") if path.exists() else "(no log)"
            parts.append(f"--- {name}.log\n" + "\n".join(text.splitlines()[-15:]))
        return "\n".join(parts)

    def wait(self, what: str, ready: Callable[[], bool], timeout: float) -> None:
        """Poll ``ready()`` every 0.1 s until it is true; fail with the daemon logs after ``timeout``."""
        end = time.monotonic() + timeout
        while not ready():
            if time.monotonic() > end:
                raise TimeoutError(f"SLURM test cluster: {what} not within {timeout:.0f} s\n{self.logs()}")
            for name, proc in self.daemons.items():
                if proc.poll() is not None:
                    raise RuntimeError(f"SLURM test cluster: {name} exited with {proc.returncode}\n{self.logs()}")
            time.sleep(0.1)


def _start(cluster: SlurmCluster, name: str, args: list[str]) -> None:
    log = open(cluster.root / f"{name}.out", "wb")  # noqa: SIM115 (the daemon keeps it open)
    cluster.daemons[name] = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=cluster.env())
    log.close()


def _stop(cluster: SlurmCluster) -> None:
    """Cancel what is left in the queue, then stop the daemons by PID, newest first."""
    if "slurmctld" in cluster.daemons and cluster.daemons["slurmctld"].poll() is None:
        with contextlib.suppress(subprocess.SubprocessError, OSError):
            jobs = cluster.queue()
            if jobs:
                cluster.client("scancel", *jobs)
                end = time.monotonic() + 15
                while cluster.queue() and time.monotonic() < end:
                    time.sleep(0.2)
    for proc in reversed(cluster.daemons.values()):
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    for proc in reversed(cluster.daemons.values()):
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@contextlib.contextmanager
def slurm_cluster(root: Path, timeout: float = 30) -> Iterator[SlurmCluster]:
    """Start munged, slurmctld and slurmd under ``root``; yield once the node is idle; stop them all."""
    node = socket.gethostname().split(".")[0]  # `hostname -s`: slurmd finds its NodeName by it
    cluster = SlurmCluster(root=root, node=node)
    (root / "state").mkdir(parents=True)
    (root / "spool").mkdir()
    cluster.conf.write_text(slurm_conf(root, node, os.cpu_count() or 1))
    key = root / "munge.key"
    key.write_bytes(os.urandom(1024))
    key.chmod(0o400)
    try:
        # --force: munged refuses to run as root (and in a folder it finds too open) without it.
        munge = [f"--key-file={key}", f"--socket={root}/munge.socket", f"--pid-file={root}/munged.pid"]
        munge += [f"--log-file={root}/munged.log", f"--seed-file={root}/munged.seed"]
        _start(cluster, "munged", ["munged", "--foreground", "--force", *munge])
        cluster.wait("munged's socket", (root / "munge.socket").exists, timeout)
        _start(cluster, "slurmctld", ["slurmctld", "-D", "-i", "-f", str(cluster.conf)])
        _start(cluster, "slurmd", ["slurmd", "-D", "-f", str(cluster.conf), "-N", node])
        cluster.wait(f"node {node} idle in sinfo", lambda: cluster.node_state() == "idle", timeout)
        yield cluster
    finally:
        _stop(cluster)
