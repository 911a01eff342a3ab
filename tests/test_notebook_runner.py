"""rovlib.studies.notebook_runner: a notebook run that cannot hang silently. Tiny notebooks written
here, run in real ipykernels on loopback: one whose kernel drops the cell's reply (what ipykernel 7
did under nbconvert), one whose kernel is stopped before a cell is sent, one that sleeps past the
stall limit; and cells that compute, in the kernel or in a child process, or print, past that limit
without being stopped. Each run is bounded by a 90 s cell timeout should the watchdog miss."""

import os
import signal
import subprocess
import sys
import time

import nbformat
import psutil
import pytest

from rovlib.studies import notebook_runner
from rovlib.studies.notebook_runner import Limits

pytestmark = pytest.mark.slow  # each test starts one or two kernels

LIMITS = Limits(reply_s=3.0, stall_s=3.0, cell_timeout_s=90, poll_s=0.5, heartbeat_s=600.0)
BOUND_S = 60.0  # a watchdog's verdict comes well before the 90 s cell timeout would
WRITE_PID = "import os\nopen('kernel.pid', 'w').write(str(os.getpid()))"
# the hang ipykernel 7 showed, made on purpose: the kernel runs the cell, says idle and never
# sends the execute_reply (ipykernel's Kernel.execute_request sends it through session.send)
DROP_REPLIES = """\
kernel = get_ipython().kernel
send = kernel.session.send
def without_replies(stream, kind, content=None, *args, **kwargs):
    if kind == "execute_reply":
        return {"content": content, "header": {"msg_type": kind}}  # not sent
    return send(stream, kind, content, *args, **kwargs)
kernel.session.send = without_replies
"""


def notebook(folder, *sources, name="tiny.ipynb"):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(s) for s in sources]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    path = folder / name
    nbformat.write(nb, path)
    return path


def run(path, limits=LIMITS, retries=1, **options):
    said = []
    began = time.monotonic()
    status = notebook_runner.run(path, path.parent / "out", limits, retries, said.append,
                                 **options)
    return status, said, time.monotonic() - began


def kernel_pid(folder):
    return int((folder / "kernel.pid").read_text())


def ended(pid):
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def stop_kernel_before_cell(folder, index, times):
    """An nbclient hook: SIGSTOP the kernel just before cell ``index`` is sent, the first
    ``times`` runs; the kernel then neither answers nor uses CPU."""
    stopped = []

    def hook(cell, cell_index):
        if cell_index == index and len(stopped) < times:
            pid = kernel_pid(folder)
            stopped.append(pid)
            os.kill(pid, signal.SIGSTOP)
    return hook, stopped


def test_a_notebook_that_runs_is_written_with_its_outputs(tmp_path):
    path = notebook(tmp_path, "print('hello')", "21 * 2")
    status, said, _ = run(path)
    assert status == 0, said
    executed = nbformat.read(tmp_path / "out" / "tiny.ipynb", as_version=4)
    assert executed.cells[0].outputs[0]["text"] == "hello\n"
    assert executed.cells[1].outputs[0]["data"]["text/plain"] == "42"
    assert said[-1].startswith(f"notebook_runner: {path}: every cell ran in")


def test_a_kernel_that_goes_idle_without_the_reply_fails_within_the_reply_limit(tmp_path):
    path = notebook(tmp_path, WRITE_PID, DROP_REPLIES, "print('never reached')")
    status, said, took = run(path, retries=0)
    assert status == 1 and took < BOUND_S
    assert said[-1] == (f"notebook_runner: {path}: cell 2 (kernel = get_ipython().kernel): "
                        f"the kernel went idle {said[-1].split('idle ')[1].split(' s')[0]} s "
                        f"ago and the cell's reply never came")
    assert 3 <= float(said[-1].split("idle ")[1].split(" s")[0]) <= 6
    assert not (tmp_path / "out" / "tiny.ipynb").exists()  # nothing written for a failed run
    assert ended(kernel_pid(tmp_path))


def test_a_kernel_that_does_not_take_the_cell_up_is_run_again_once(tmp_path):
    hook, stopped = stop_kernel_before_cell(tmp_path, 1, times=1)
    path = notebook(tmp_path, WRITE_PID, "print('second cell')")
    status, said, took = run(path, on_cell_execute=hook)
    assert status == 0 and took < BOUND_S, said
    assert len(stopped) == 1 and ended(stopped[0])  # the stopped kernel was ended
    assert said[0].startswith(f"notebook_runner: {path}: cell 2 (print('second cell')): the "
                              f"kernel has not taken the cell up in ")
    assert said[0].endswith("s (no message for it, no CPU); running the notebook again in a new "
                            "kernel")
    assert said[-1].endswith("(2 runs); written to " + str(tmp_path / "out" / "tiny.ipynb"))
    executed = nbformat.read(tmp_path / "out" / "tiny.ipynb", as_version=4)
    assert executed.cells[1].outputs[0]["text"] == "second cell\n"


def test_a_kernel_that_hangs_again_fails_after_one_more_run(tmp_path):
    hook, stopped = stop_kernel_before_cell(tmp_path, 1, times=2)
    path = notebook(tmp_path, WRITE_PID, "1 + 1")
    status, said, took = run(path, on_cell_execute=hook)
    assert status == 1 and took < 2 * BOUND_S
    assert len(stopped) == 2 and stopped[0] != stopped[1] and all(map(ended, stopped))
    assert said[-1].endswith("(no message for it, no CPU) (also on 1 run before)")


def test_a_cell_that_sleeps_past_the_stall_limit_fails_and_is_not_run_again(tmp_path):
    path = notebook(tmp_path, WRITE_PID, "import time\ntime.sleep(600)")
    status, said, took = run(path, Limits(reply_s=3.0, stall_s=4.0, cell_timeout_s=90,
                                          poll_s=0.5))
    assert status == 1 and took < BOUND_S
    assert len(said) == 1 and said[0].startswith(
        f"notebook_runner: {path}: cell 2 (import time): no output and no CPU for ")
    assert said[0].endswith("s (--stall-limit 4 s)")
    assert ended(kernel_pid(tmp_path))


def test_computing_or_printing_past_the_stall_limit_is_progress(tmp_path):
    """Three cells of 6 s each, twice the stall limit, none stopped: one that computes in the
    kernel, one whose child process computes (a campaign's workers), one that prints while it
    sleeps (a progress bar)."""
    computes = "import time\nt = time.time()\nwhile time.time() - t < 6:\n    pass"
    child = ("import subprocess, sys\nsubprocess.run([sys.executable, '-c', "
             "'import time\\nt = time.time()\\nwhile time.time() - t < 6: pass'], check=True)")
    prints = "import time, sys\nfor i in range(12):\n    print(i, file=sys.stderr)\n    time.sleep(0.5)"
    path = notebook(tmp_path, computes, child, prints)
    status, said, _ = run(path, Limits(reply_s=3.0, stall_s=3.0, cell_timeout_s=90, poll_s=0.5,
                                       heartbeat_s=2.5), retries=0)
    assert status == 0, said
    assert "every cell ran" in said[-1]
    beats = said[:-1]  # the heartbeat: a line on each cell every 2.5 s while it runs
    assert beats and all(" running for " in line and "CPU-min in the kernel and its workers"
                         in line for line in beats), beats
    assert {line.split(" (")[0] for line in beats} == {"cell 1", "cell 2", "cell 3"}


def test_a_cell_that_raises_fails_the_run_naming_the_error(tmp_path):
    path = notebook(tmp_path, "x = 1", "assert x == 2, 'x is not two'")
    status, said, _ = run(path)
    assert status == 1
    assert said[-1] == f"notebook_runner: {path}: a cell raised AssertionError: x is not two"
    assert "assert x == 2" in said[0]  # the cell's traceback before it


def test_the_command_names_a_missing_notebook_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, "-m", "rovlib.studies.notebook_runner",
                           str(tmp_path / "none.ipynb")], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2
    assert done.stderr == f"notebook_runner: error: {tmp_path / 'none.ipynb'}: no such notebook " \
                          f"(.ipynb)\n"


def test_a_terminated_run_ends_its_kernel(tmp_path):
    """SIGTERM to the runner (make stopped, a user's kill): the kernel, in a session of its own,
    and the worker it started are ended too."""
    worker = "import subprocess, sys\nchild = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)'])\nopen('worker.pid', 'w').write(str(child.pid))"
    path = notebook(tmp_path, WRITE_PID, worker, "import time\ntime.sleep(600)")
    runner = subprocess.Popen([sys.executable, "-m", "rovlib.studies.notebook_runner", str(path),
                               "--output-dir", str(tmp_path / "out"), "--poll", "0.5"],
                              stderr=subprocess.PIPE, text=True)
    try:
        began = time.monotonic()
        while not (tmp_path / "worker.pid").exists() and time.monotonic() - began < BOUND_S:
            time.sleep(0.2)
        time.sleep(1.5)  # the watchdog has looked at the kernel's processes by now
        runner.send_signal(signal.SIGTERM)
        err = runner.communicate(timeout=BOUND_S)[1]
    finally:
        if runner.poll() is None:
            runner.kill()
    assert runner.returncode == 128 + signal.SIGTERM
    assert err.splitlines()[-1] == f"notebook_runner: {path}: terminated"
    pids = [kernel_pid(tmp_path), int((tmp_path / "worker.pid").read_text())]
    deadline = time.monotonic() + 10
    while not all(map(ended, pids)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert all(map(ended, pids))
