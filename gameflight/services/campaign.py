"""``gameflight campaign`` as a library call: fly a Monte Carlo campaign, stream its rows, summarise, draw.

Where the batches run: in this process (``workers=1``), in a local pool of worker processes (the default,
2), or on an existing Dask distributed cluster (``scheduler="tcp://HOST:PORT"``; the optional extra
``gameflight[cluster]``). Each task is one batch (:class:`~gameflight.sim.campaign.CampaignTask`); the
rows do not depend on where or in which order the batches run.

Files in the output folder: ``flights.csv`` (one row per flight, appended as batches finish, sorted at the
end), ``campaign.json`` (the campaign's hash, written before the first row: ``--resume`` refuses a folder of
another campaign), ``summary.json`` and the figures ``error_cdf.png``, ``error_vs_parameters.png``,
``outcomes.png``. A bad campaign file writes nothing.
"""

from __future__ import annotations

import json
import math
import shlex
import socket
import struct
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

from gameflight.config.campaign import (
    CONTROLLER_VARIANTS,
    MAX_BATCH_SIZE,
    QUANTITY_BY_KEY,
    Campaign,
    flight_sitl,
    load_campaign,
    variant_mission,
)
from gameflight.errors import FlightAborted, InputError, LinkError
from gameflight.report.campaign_plots import plot_error_cdf, plot_error_vs_parameters, plot_outcomes
from gameflight.report.flight_plots import plot_flight
from gameflight.sim.batch import simulate_batch
from gameflight.sim.campaign import (
    CampaignTask,
    ControllerStats,
    ResultsFile,
    columns,
    error_by_parameter,
    error_cdfs,
    flight_row,
    fly_task,
    outcome_counts,
    schedule_for,
    summarize,
)
from gameflight.sim.log import write_flight_log
from gameflight.sim.metrics import OUTCOMES

__all__ = ["CampaignOutcome", "CampaignFlight", "run_campaign", "reproduce_flight", "reproduce_command"]

RESULTS_FILE = "flights.csv"
META_FILE = "campaign.json"
SUMMARY_FILE = "summary.json"


@dataclass(frozen=True, eq=False)
class CampaignOutcome:
    """What :func:`run_campaign` did."""

    campaign: Campaign
    output: Path
    csv_path: Path
    summary_path: Path
    figures: tuple[Path, ...]
    stats: tuple[ControllerStats, ...]
    flown: int  #: flights flown by this run
    skipped: int  #: flights already in the file (``--resume``)
    wall_time_s: float  #: of this run's flights
    where: str  #: "this process", "2 local processes" or "the Dask cluster at tcp://..."

    @property
    def flights_per_s(self) -> float:
        return self.flown / self.wall_time_s if self.wall_time_s > 0 else math.nan

    def as_dict(self) -> dict[str, Any]:
        """What ``gameflight campaign --json`` prints (and summary.json holds)."""
        return {
            "campaign": self.campaign.name,
            "hash": self.campaign.content_hash(),
            "seed": self.campaign.seed,
            "flights": self.campaign.flights,
            "missions": [m.name for m in self.campaign.mission_configs],
            "controllers": list(self.campaign.controllers),
            "drawn": [q.key for q in self.campaign.uncertain.drawn()],
            "flown": self.flown,
            "skipped": self.skipped,
            "wall_time_s": self.wall_time_s,
            "flights_per_s": self.flights_per_s,
            "where": self.where,
            "csv_file": str(self.csv_path),
            "figures": [str(f) for f in self.figures],
            "controllers_summary": [_with_commands(s, self.campaign) for s in self.stats],
        }


def reproduce_command(campaign: Campaign, mission_index: int, flight: int, controller: str) -> str:
    """The command that flies one campaign flight alone (``gameflight sitl --from-campaign``)."""
    mission = campaign.mission_configs[mission_index]
    return shlex.join(
        [
            "gameflight",
            "sitl",
            _shown(mission.source_path),
            "--from-campaign",
            _shown(campaign.source_path),
            "--flight",
            str(flight),
            "--controller",
            controller,
        ]
    )


def _shown(path) -> str:
    """A path relative to the working directory when it lies below it, else absolute."""
    p = Path(path)
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def _with_commands(stats: ControllerStats, campaign: Campaign) -> dict[str, Any]:
    d = stats.as_dict()
    index = [m.name for m in campaign.mission_configs].index(stats.mission)
    for row in d["worst"]:
        row["command"] = reproduce_command(campaign, index, row["flight"], stats.controller)
    return d


def _tasks(campaign: Campaign, batch_size: int, done: set) -> list[CampaignTask]:
    tasks = []
    for mi, mission in enumerate(campaign.mission_configs):
        for controller in campaign.controllers:
            todo = [i for i in range(campaign.flights) if (mission.name, controller, i) not in done]
            for k in range(0, len(todo), batch_size):
                tasks.append(CampaignTask(campaign, mi, controller, tuple(todo[k : k + batch_size])))
    return tasks


def _check_output(output: Path, campaign: Campaign, resume: bool) -> ResultsFile:
    """The results file, after checking the folder: another campaign's results are never touched."""
    results = ResultsFile(output / RESULTS_FILE, columns(campaign))
    meta_path = output / META_FILE
    existing = results.header_of_existing()
    if existing is None and not meta_path.exists():
        return results
    if not resume:
        raise InputError(
            f"{output} already holds a campaign's results: --resume to continue it, or choose another --output"
        )
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise InputError(f"{meta_path}: missing or unreadable, so {output} cannot be resumed") from None
    if meta.get("hash") != campaign.content_hash():
        raise InputError(
            f"{output} holds the results of another campaign ({meta.get('campaign')!r}, hash "
            f"{str(meta.get('hash'))[:12]}...; this one is {campaign.content_hash()[:12]}...): choose another --output"
        )
    if existing is not None and existing != results.columns:
        raise InputError(f"{results.path}: its columns are not this campaign's")
    return results


def run_campaign(
    campaign_path: Path,
    *,
    output: Optional[Path] = None,
    workers: int = 2,
    scheduler: Optional[str] = None,
    resume: bool = False,
    flights: Optional[int] = None,
    batch_size: Optional[int] = None,
    figures: bool = True,
    on_progress: Optional[Callable[[int, int], None]] = None,
    connect_timeout_s: float = 10.0,
) -> CampaignOutcome:
    """Fly the campaign; stream its rows to ``output/flights.csv``; summarise and draw.

    Parameters
    ----------
    campaign_path : the campaign YAML file.
    output : the output folder (default ``campaign/NAME`` in the current directory).
    workers : local worker processes (1: in this process); ignored with ``scheduler``.
    scheduler : the address of a Dask distributed scheduler (``tcp://HOST:PORT``).
    resume : continue the results in ``output`` (their hash must be this campaign's); rows present are skipped.
    flights : fly this many worlds instead of the file's ``flights`` (the same first worlds: rows do not change).
    batch_size : flights per task instead of the file's ``batch_size``.
    on_progress : ``on_progress(done, total)`` in flights of this run: once with 0, then as batches finish.
    connect_timeout_s : how long to try to reach the scheduler, s.

    Raises :class:`~gameflight.errors.InputError` (exit 2) for a bad file, option or output folder (nothing is
    written then); :class:`~gameflight.errors.LinkError` (exit 3) when the scheduler cannot be reached.
    """
    campaign = load_campaign(campaign_path)
    if flights is not None:
        if flights < 1:
            raise InputError(f"--flights {flights}: at least 1")
        campaign = campaign.model_copy(update={"flights": int(flights)})
    if batch_size is not None and not 1 <= batch_size <= MAX_BATCH_SIZE:
        raise InputError(
            f"--batch-size {batch_size}: from 1 to {MAX_BATCH_SIZE} (the flights of a task are held in memory)"
        )
    if workers < 1:
        raise InputError(f"--workers {workers}: at least 1")
    size = int(batch_size or campaign.batch_size)
    output = Path(output) if output is not None else Path("campaign") / campaign.name
    results = _check_output(output, campaign, resume)
    for m in campaign.mission_configs:  # a game without a saddle point is bad input: found before writing
        for controller in campaign.controllers:
            schedule_for(m, controller)
    client = _dask_client(scheduler, connect_timeout_s) if scheduler is not None else None  # before any file
    done = results.done_keys() if resume else set()
    tasks = _tasks(campaign, size, done)
    total = sum(len(t.flights) for t in tasks)
    output.mkdir(parents=True, exist_ok=True)
    meta = {"campaign": campaign.name, "hash": campaign.content_hash(), "columns": list(results.columns)}
    (output / META_FILE).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    results.open(resume)
    if on_progress is not None:
        on_progress(0, total)
    t0 = time.perf_counter()
    flown = 0

    def finished(rows) -> None:
        nonlocal flown
        results.append(rows)
        flown += len(rows)
        if on_progress is not None:
            on_progress(flown, total)

    try:
        if client is not None:
            where = f"the Dask cluster at {scheduler}"
            _run_dask(tasks, client, finished)
        elif workers == 1 or len(tasks) <= 1:
            where = "this process"
            for task in tasks:
                finished(fly_task(task))
        else:
            where = f"{workers} local processes"
            _run_pool(tasks, workers, finished)
    finally:
        results.close()
        if client is not None:
            client.close()
    wall = time.perf_counter() - t0
    order = {
        (m.name, c): k
        for k, (m, c) in enumerate((m, c) for m in campaign.mission_configs for c in campaign.controllers)
    }
    rows = results.finish(order)
    stats = tuple(summarize(rows, campaign))
    figs: list[Path] = []
    if figures:
        tracked = campaign.outcome.tracked_max_error_m
        title = f"{campaign.name}: {campaign.flights} worlds"
        figs.append(
            plot_error_cdf(error_cdfs(rows, campaign), output / "error_cdf.png", tracked_m=tracked, title=title)
        )
        if campaign.uncertain.drawn():
            units = {k: QUANTITY_BY_KEY[k].unit for k in QUANTITY_BY_KEY}
            figs.append(
                plot_error_vs_parameters(
                    error_by_parameter(rows, campaign),
                    units,
                    output / "error_vs_parameters.png",
                    tracked_m=tracked,
                    title=title,
                )
            )
        figs.append(plot_outcomes(outcome_counts(stats, campaign), OUTCOMES, output / "outcomes.png", title=title))
    outcome = CampaignOutcome(
        campaign=campaign,
        output=output,
        csv_path=results.path,
        summary_path=output / SUMMARY_FILE,
        figures=tuple(figs),
        stats=stats,
        flown=flown,
        skipped=len(done),
        wall_time_s=wall,
        where=where,
    )
    (output / SUMMARY_FILE).write_text(json.dumps(_json_safe(outcome.as_dict()), indent=2) + "\n", encoding="utf-8")
    return outcome


def _run_pool(tasks: list[CampaignTask], workers: int, finished: Callable) -> None:
    """The tasks on a local pool; rows handed to ``finished`` as batches complete. Ctrl-C cancels the rest."""
    pool = ProcessPoolExecutor(max_workers=workers)
    try:
        pending = {pool.submit(fly_task, t) for t in tasks}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                finished(fut.result())
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _dask_client(scheduler: str, timeout_s: float):
    """A Dask distributed client of the scheduler at ``scheduler``; LinkError when it cannot be reached."""
    try:
        from distributed import Client
    except ImportError:
        raise InputError(
            "--scheduler needs Dask distributed: pip install 'gameflight[cluster]' (here and on the workers)"
        ) from None
    _probe_scheduler(scheduler, timeout_s)
    # Client's own timeout did not bound a handshake that never completes (a silent server: > 200 s), and a
    # reply that is not Dask's made it allocate what the first 8 bytes said (3 EiB: MemoryError): it is built on
    # a daemon thread waited for at most timeout_s, and whatever it raises is a LinkError
    box: dict = {}

    def connect() -> None:
        try:
            box["client"] = Client(scheduler, timeout=f"{timeout_s}s")
        except BaseException as exc:  # noqa: BLE001 - reported below as a LinkError
            box["error"] = exc

    thread = threading.Thread(target=connect, name="dask-connect", daemon=True)
    thread.start()
    thread.join(timeout_s + 1.0)
    if "client" in box:
        return box["client"]
    if "error" in box:
        exc = box["error"]
        raise LinkError(f"cannot reach the Dask scheduler {scheduler}: {type(exc).__name__}: {exc}") from None
    raise LinkError(f"the Dask scheduler {scheduler} did not complete its handshake within {timeout_s:g} s")


#: the largest first message a Dask scheduler is believed to send (its handshake is about 60 bytes)
_MAX_HANDSHAKE_BYTES = 1 << 20


def _probe_scheduler(scheduler: str, timeout_s: float) -> None:
    """LinkError unless a TCP server at ``scheduler`` (``tcp://HOST:PORT``) sends a Dask handshake within
    ``timeout_s``: a Dask scheduler speaks first (a frame whose 8-byte little-endian length is small); a silent
    server or an HTTP one (which waits for a request) sends nothing, a stranger sends something else."""
    if not scheduler.startswith("tcp://"):
        return  # another transport (tls://, inproc://): Client's own checks, bounded by the thread above
    host, _, port = scheduler[len("tcp://") :].rstrip("/").rpartition(":")
    try:
        port_n = int(port)
    except ValueError:
        raise InputError(f"--scheduler {scheduler}: expected tcp://HOST:PORT") from None
    deadline = time.monotonic() + timeout_s
    try:
        with socket.create_connection((host.strip("[]"), port_n), timeout=timeout_s) as sock:
            head = b""
            while len(head) < 8:
                sock.settimeout(max(0.01, deadline - time.monotonic()))
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    raise LinkError(f"the server at {scheduler} closed the connection: not a Dask scheduler")
                head += chunk
    except TimeoutError:
        raise LinkError(
            f"the server at {scheduler} sent no Dask handshake within {timeout_s:g} s: not a Dask scheduler "
            "(or not answering)"
        ) from None
    except OSError as exc:
        raise LinkError(f"cannot reach the Dask scheduler {scheduler}: {exc.strerror or exc}") from None
    (length,) = struct.unpack("<Q", head)
    if not 0 < length <= _MAX_HANDSHAKE_BYTES:
        raise LinkError(f"the server at {scheduler} answered {head!r}: not a Dask scheduler's handshake")


def _run_dask(tasks: list[CampaignTask], client, finished: Callable) -> None:
    """The tasks on a Dask distributed cluster (each one ``client.submit``); rows handed over as they complete."""
    from distributed import as_completed

    futures = [client.submit(fly_task, t, pure=False) for t in tasks]
    try:
        for fut in as_completed(futures):
            finished(fut.result())
    except BaseException:
        client.cancel(futures)
        raise


def _json_safe(value):
    """NaN and infinities as null (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


# ---- one flight alone ----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CampaignFlight:
    """One campaign flight flown alone (``gameflight sitl --from-campaign``): its row, as in flights.csv."""

    campaign: Campaign
    row: dict[str, Any]
    command: str
    result: Any = None  #: the FlightResult (None: not flown to its end)
    log_path: Optional[Path] = None
    plot_path: Optional[Path] = None


def reproduce_flight(
    campaign_path: Path,
    mission_path: Path,
    *,
    flight: int,
    controller: str = "game",
    log: Optional[Path] = None,
    plot: Optional[Path] = None,
) -> CampaignFlight:
    """Fly world ``flight`` of the campaign on ``mission_path`` (one of its missions) with ``controller`` (one of
    its controllers, :data:`~gameflight.config.campaign.CONTROLLER_VARIANTS`): the row flights.csv has for it.

    Raises :class:`~gameflight.errors.InputError` for a mission, controller or flight not in the campaign.
    """
    campaign = load_campaign(campaign_path)
    index = campaign.mission_index(mission_path)
    if index < 0:
        names = ", ".join(str(m.source_path) for m in campaign.mission_configs)
        raise InputError(f"{mission_path} is not a mission of campaign {campaign.name} ({names})")
    if controller not in CONTROLLER_VARIANTS:
        raise InputError(f"--controller {controller!r}: choose one of {', '.join(CONTROLLER_VARIANTS)}")
    if flight < 0:
        raise InputError(f"--flight {flight}: must be >= 0")
    for path, suffix, option in ((log, ".csv", "--log"), (plot, ".png", "--plot")):
        if path is not None and path.suffix.lower() != suffix:
            raise InputError(f"{option} {path}: the file must end in {suffix}")
    mission = campaign.mission_configs[index]
    variant = CONTROLLER_VARIANTS[controller]
    planned = variant_mission(mission, controller)
    schedule = schedule_for(mission, controller)
    world, sitl = flight_sitl(campaign, mission, flight)
    try:
        (result,) = simulate_batch(
            planned, schedule, [sitl], variant.base, hover_estimator=variant.hover_estimator, keep_series=True
        )
    except FlightAborted:
        result = None
    row = flight_row(campaign, mission, controller, flight, world, sitl.seed, result)
    if result is not None and log is not None:
        write_flight_log(result, log)
    if result is not None and plot is not None:
        plot_flight(result, plot, window=result.summary().window_s)
    return CampaignFlight(
        campaign=campaign,
        row=row,
        command=reproduce_command(campaign, index, flight, controller),
        result=result,
        log_path=log if result is not None else None,
        plot_path=plot if result is not None else None,
    )
