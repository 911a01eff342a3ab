"""Run a notebook to its end, or fail within minutes saying why: never wait for ever.

``python -m rovlib.studies.notebook_runner NOTEBOOK --output-dir DIR`` is what ``make reproduce``
and ``make campaign`` run for each notebook, in place of ``jupyter nbconvert --execute``. It
executes the cells with nbclient as nbconvert does (a kernel of the notebook's kernelspec, started
in the notebook's folder; the executed notebook written to ``DIR/NAME.ipynb``, only when every
cell has run) and watches each cell while it runs:

- **A kernel that does not answer** (``KernelSilent``): it went idle after the cell and the cell's
  reply did not come, or it did not take the cell up at all (no message for it and no CPU), for
  ``--reply-limit`` seconds (120 by default; a reply follows the idle status within milliseconds).
  This is the hang ipykernel 7 has shown (docs/reproducing.md, "Notebook runs that cannot hang"),
  where nbconvert would wait out its 10-hour cell timeout. The notebook is run again once from
  its start in a new kernel (``--retries``; the result cache makes what was already flown quick);
  if that hangs too, the run fails.
- **A cell that makes no progress** (``NoProgress``): no output from it and no CPU time in the
  kernel or any process it started, for ``--stall-limit`` seconds (600 by default). The run fails
  at once: the notebook's own code is waiting on something, and running it again would wait
  again. A long cell that computes is progress all along, whether the kernel computes or its
  workers do (notebook 07's campaign: hours of flights on both cores, in worker processes), and so
  is every line it prints (a tqdm bar on stderr too).
- ``--cell-timeout`` bounds any one cell (36000 s, nbconvert's setting before).

CPU time counts as progress where the kernel and its descendants (``psutil``) used at least
``--cpu-share`` of one core between two looks (5 % by default; an idle ipykernel uses well under
1 %). A line every ``--heartbeat`` seconds says how long the cell has run and how much CPU it has
used, so a log of an hours-long cell shows that it moves.

A cell that raises fails the run with its traceback, as under nbconvert. Every failure ends with
one line, ``notebook_runner: NOTEBOOK: ...``, and exit status 1; a mistake in the command (no such
notebook) is one line and status 2. The kernel and every process it started are ended, whatever
the outcome.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import nbformat
import psutil
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

PROG = "notebook_runner"
REPLY_LIMIT_S = 120.0
STALL_LIMIT_S = 600.0
CELL_TIMEOUT_S = 36000
CPU_SHARE = 0.05
HEARTBEAT_S = 600.0
POLL_S = 5.0  # how often the watchdog looks


class Stuck(Exception):
    """The watchdog's verdict on a cell: the message says which cell and why."""


class KernelSilent(Stuck):
    """The kernel does not answer: idle without the cell's reply, or the cell never taken up."""


class NoProgress(Stuck):
    """A cell that printed nothing and used no CPU for the stall limit."""


@dataclass(frozen=True)
class Limits:
    """The watchdog's limits and its pace in seconds, ``cpu_share`` of one core (the module's
    docstring)."""

    reply_s: float = REPLY_LIMIT_S
    stall_s: float = STALL_LIMIT_S
    cell_timeout_s: int = CELL_TIMEOUT_S
    cpu_share: float = CPU_SHARE
    heartbeat_s: float = HEARTBEAT_S
    poll_s: float = POLL_S


@dataclass
class _Watch:
    """What the kernel has said about the cell running now, and when (``time.monotonic``)."""

    started: float
    last_message: float | None = None
    busy: bool = False
    idle_at: float | None = None


def _cell_name(cell, index: int) -> str:
    first = next((line.strip() for line in cell.source.splitlines() if line.strip()), "")
    return f"cell {index + 1}" + (f" ({first[:60]})" if first else "")  # counted from 1


class WatchedClient(NotebookClient):
    """nbclient's ``NotebookClient`` whose every code cell runs beside a watchdog
    (``KernelSilent``, ``NoProgress``; the module's docstring)."""

    def __init__(self, nb, limits: Limits = Limits(), say=None, exit_on_signal: bool = False,
                 **kwargs):
        super().__init__(nb, timeout=int(limits.cell_timeout_s), **kwargs)
        self.limits = limits
        self.exit_on_signal = exit_on_signal  # the command's: Ctrl-C, SIGTERM end all (_stopped)
        self.say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self.watch: _Watch | None = None
        self.alive_task: asyncio.Task | None = None
        self.seen: dict = {}  # every process seen under the kernel, to end at the close

    def process_message(self, msg, cell, cell_index):
        # only messages whose parent is this cell's request arrive here (nbclient filters)
        watch = self.watch
        if watch is not None:
            watch.last_message = time.monotonic()
            if msg["msg_type"] == "status":
                state = msg["content"].get("execution_state")
                if state == "busy":
                    watch.busy = True
                elif state == "idle":
                    watch.idle_at = time.monotonic()
        return super().process_message(msg, cell, cell_index)

    async def async_execute_cell(self, cell, cell_index, execution_count=None,
                                 store_history=True):
        if cell.cell_type != "code" or not cell.source.strip():
            return await super().async_execute_cell(cell, cell_index, execution_count,
                                                    store_history)
        if self.exit_on_signal:  # over nbclient's own handlers, set when its kernel started
            loop = asyncio.get_running_loop()
            for signum in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(signum, _stopped, signum, None)
        self.watch = _Watch(started=time.monotonic())
        run = asyncio.ensure_future(super().async_execute_cell(
            cell, cell_index, execution_count, store_history))
        guard = asyncio.ensure_future(self._guard(cell, cell_index))
        await asyncio.wait({run, guard}, return_when=asyncio.FIRST_COMPLETED)
        if run.done():  # the cell ended (a verdict in the same instant is moot)
            guard.cancel()
            with contextlib.suppress(asyncio.CancelledError, Stuck):
                await guard
            return run.result()  # a cell's error is raised here, as nbclient raises it
        run.cancel()  # the watchdog has spoken: stop waiting for the reply
        with contextlib.suppress(BaseException):
            await run
        alive = self.alive_task  # nbclient's liveness poll: ended here, or it outlives the cell
        if alive is not None and not alive.done():
            alive.cancel()
            with contextlib.suppress(BaseException):
                await alive
        self.shutdown_kernel = "immediate"  # a wedged kernel gets no polite request
        raise guard.exception()

    async def _async_poll_kernel_alive(self) -> None:
        self.alive_task = asyncio.current_task()
        await super()._async_poll_kernel_alive()

    def _kernel_process(self):
        provisioner = getattr(self.km, "provisioner", None)
        pid = getattr(provisioner, "pid", None)
        if pid is None:
            pid = getattr(getattr(provisioner, "process", None), "pid", None)
        try:
            return None if pid is None else psutil.Process(pid)
        except psutil.Error:
            return None

    def _tree_cpu(self, kernel) -> float | None:
        """CPU seconds of the kernel and its live descendants (and what it has reaped)."""
        if kernel is None:
            return None
        try:
            processes = [kernel, *kernel.children(recursive=True)]
        except psutil.Error:
            return None
        total = 0.0
        for process in processes:
            self.seen.setdefault(process.pid, process)
            try:
                t = process.cpu_times()
            except psutil.Error:
                continue
            total += t.user + t.system + t.children_user + t.children_system
        return total

    async def _guard(self, cell, cell_index: int) -> None:
        limits, watch = self.limits, self.watch
        name = _cell_name(cell, cell_index)
        kernel = self._kernel_process()
        cpu_start = last_cpu = self._tree_cpu(kernel)
        last_look = last_active = watch.started
        next_heartbeat = watch.started + limits.heartbeat_s
        while True:
            await asyncio.sleep(limits.poll_s)
            now = time.monotonic()
            cpu = self._tree_cpu(kernel)
            if cpu is not None and last_cpu is not None and \
                    cpu - last_cpu >= limits.cpu_share * (now - last_look):
                last_active = now
            last_cpu, last_look = cpu, now
            quiet_since = max(last_active, watch.last_message or watch.started)
            if watch.idle_at is not None and now - watch.idle_at > limits.reply_s:
                raise KernelSilent(
                    f"{name}: the kernel went idle {now - watch.idle_at:.0f} s ago and the "
                    f"cell's reply never came")
            if not watch.busy and now - quiet_since > limits.reply_s:
                raise KernelSilent(
                    f"{name}: the kernel has not taken the cell up in {now - quiet_since:.0f}"
                    f" s (no message for it, no CPU)")
            if now - quiet_since > limits.stall_s:
                raise NoProgress(
                    f"{name}: no output and no CPU for {now - quiet_since:.0f} s "
                    f"(--stall-limit {limits.stall_s:g} s)")
            if now >= next_heartbeat:
                used = "" if cpu is None or cpu_start is None else \
                    f", {(cpu - cpu_start) / 60:.1f} CPU-min in the kernel and its workers"
                self.say(f"{name}: running for {(now - watch.started) / 60:.1f} min{used}")
                next_heartbeat = now + limits.heartbeat_s



_RUNNING: dict = {}  # the client running now and its notebook, for _stopped


def _end(processes: dict) -> None:
    """End every process of ``processes`` still running (the kernel's, after its shutdown)."""
    alive = [p for p in processes.values() if p.is_running() and p.pid != os.getpid()]
    for process in alive:
        with contextlib.suppress(psutil.Error):
            process.terminate()
    _, left = psutil.wait_procs(alive, timeout=5)
    for process in left:
        with contextlib.suppress(psutil.Error):
            process.kill()


def execute(path: Path, limits: Limits = Limits(), say=None, **client_options):
    """The notebook at ``path`` executed, every cell watched (``WatchedClient``); raises
    ``KernelSilent``, ``NoProgress`` or what nbclient raises (a cell's error, a dead kernel)."""
    notebook = nbformat.read(path, as_version=4)
    client = WatchedClient(notebook, limits=limits, say=say,
                           resources={"metadata": {"path": str(Path(path).parent)}},
                           **client_options)
    _RUNNING.update(client=client, path=path)
    try:
        client.execute()
    finally:
        _end(client.seen)
        _RUNNING.pop("client", None)
    return notebook


def _write(notebook, target: Path) -> None:
    """``notebook`` to ``target`` through a temporary file renamed into place."""
    target.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=target.parent, prefix=".", suffix=".ipynb")
    os.close(handle)
    try:
        nbformat.write(notebook, temporary)
        os.replace(temporary, target)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def run(path: Path, output_dir: Path, limits: Limits = Limits(), retries: int = 1,
        say=None, **client_options) -> int:
    """Execute ``path`` into ``output_dir/NAME.ipynb``; 0 when every cell ran, else 1 with one
    line on stderr. A kernel that does not answer gets the notebook again in a new kernel, up to
    ``retries`` times."""
    say = say or (lambda text: print(text, file=sys.stderr, flush=True))

    started = time.monotonic()
    attempt = 0
    while True:
        attempt += 1
        try:
            notebook = execute(path, limits, say, **client_options)
        except KernelSilent as why:
            if attempt <= retries:
                say(f"{PROG}: {path}: {why}; running the notebook again in a new kernel")
                continue
            again = f" (also on {attempt - 1} run{'s' * (attempt > 2)} before)" if attempt > 1 else ""
            say(f"{PROG}: {path}: {why}{again}")
            return 1
        except NoProgress as why:
            say(f"{PROG}: {path}: {why}")
            return 1
        except CellTimeoutError as error:
            say(str(error))
            say(f"{PROG}: {path}: a cell ran past --cell-timeout {limits.cell_timeout_s} s")
            return 1
        except CellExecutionError as error:
            say(str(error))
            say(f"{PROG}: {path}: a cell raised {error.ename}: {error.evalue}".rstrip())
            return 1
        except DeadKernelError as error:
            say(f"{PROG}: {path}: the kernel died ({error})")
            return 1
        break
    target = Path(output_dir) / Path(path).name
    _write(notebook, target)
    say(f"{PROG}: {path}: every cell ran in {time.monotonic() - started:.0f} s"
        + (f" ({attempt} runs)" if attempt > 1 else "") + f"; written to {target}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=f"python -m rovlib.studies.{PROG}",
        description="Execute a notebook with nbclient, each cell watched: a kernel that does not "
                    "answer or a cell that makes no progress fails the run within minutes.")
    parser.add_argument("notebook", type=Path)
    parser.add_argument("--output-dir", type=Path, default=Path("build/executed"),
                        help="where the executed notebook goes (default build/executed)")
    parser.add_argument("--reply-limit", type=float, default=REPLY_LIMIT_S, metavar="S",
                        help="a kernel idle without the cell's reply, or not taking the cell up, "
                             f"this long is a hang (default {REPLY_LIMIT_S:g})")
    parser.add_argument("--stall-limit", type=float, default=STALL_LIMIT_S, metavar="S",
                        help="a cell with no output and no CPU this long fails the run "
                             f"(default {STALL_LIMIT_S:g})")
    parser.add_argument("--cell-timeout", type=int, default=CELL_TIMEOUT_S, metavar="S",
                        help=f"the most any one cell may take (default {CELL_TIMEOUT_S})")
    parser.add_argument("--cpu-share", type=float, default=CPU_SHARE, metavar="F",
                        help="the share of one core that counts as computing (default "
                             f"{CPU_SHARE:g})")
    parser.add_argument("--heartbeat", type=float, default=HEARTBEAT_S, metavar="S",
                        help=f"a line on a running cell this often (default {HEARTBEAT_S:g})")
    parser.add_argument("--poll", type=float, default=POLL_S, metavar="S",
                        help=f"how often the watchdog looks (default {POLL_S:g})")
    parser.add_argument("--retries", type=int, default=1,
                        help="runs again after a kernel that does not answer (default 1)")
    args = parser.parse_args(argv)
    if not args.notebook.is_file() or args.notebook.suffix != ".ipynb":
        parser.exit(2, f"{PROG}: error: {args.notebook}: no such notebook (.ipynb)\n")
    limits = Limits(args.reply_limit, args.stall_limit, args.cell_timeout, args.cpu_share,
                    args.heartbeat, args.poll)
    for option, value in (("--reply-limit", limits.reply_s), ("--stall-limit", limits.stall_s),
                          ("--cell-timeout", limits.cell_timeout_s), ("--poll", limits.poll_s),
                          ("--heartbeat", limits.heartbeat_s)):
        if not value > 0:
            parser.exit(2, f"{PROG}: error: {option} must be positive, got {value:g}\n")
    if not 0 < limits.cpu_share < 1 or args.retries < 0:
        parser.exit(2, f"{PROG}: error: --cpu-share must be between 0 and 1 and --retries at "
                       f"least 0\n")
    for signum in (signal.SIGINT, signal.SIGTERM):  # Ctrl-C or a kill ends the kernel too
        signal.signal(signum, _stopped)
    return run(args.notebook, args.output_dir, limits, args.retries, exit_on_signal=True)


def _stopped(signum, frame):
    """Ctrl-C or SIGTERM: the kernel runs in a session of its own, so the signal does not reach
    it or its workers. End them here, say so in one line and exit with the shell's status for
    the signal (130, 143); nothing is written. At once: nbclient's own handlers would interrupt
    the cell, report it as the cell's KeyboardInterrupt and leave its shutdown half done."""
    client = _RUNNING.get("client")
    if client is not None:
        kernel = client._kernel_process()
        if kernel is not None:
            client._tree_cpu(kernel)  # every process under the kernel now, into client.seen
        _end(client.seen)
    word = "interrupted" if signum == signal.SIGINT else "terminated"
    print(f"{PROG}: {_RUNNING.get('path', '')}: {word}", file=sys.stderr, flush=True)
    os._exit(128 + signum)


if __name__ == "__main__":
    sys.exit(main())
