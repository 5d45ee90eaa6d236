"""
Many bags: expanding the inputs, parallel replay over processes or a cluster, the summary table.

* ``jobs`` > 1: a local process pool (fork), one bag per task.
* ``scheduler``: the bags as tasks on a dask.distributed cluster (the
  optional dependency ``distributed``, extra ``fleet``): the scheduler at
  that address hands each bag to a worker (``dask worker ADDRESS``), which
  replays it with the same :func:`~acbb_ros.replay.engine.replay_bag` and
  writes its outputs to ``out/<name>`` itself. The bags and ``out`` must be
  on a file system that the workers see under the same paths (paths are
  made absolute before they are sent); only the small
  :class:`~acbb_ros.replay.engine.ReplayResult` comes back.
"""

from __future__ import annotations

import threading
import uuid
from pathlib import Path

from acbb_ros.errors import AcbbError, ConfigError
from acbb_ros.errors import ReplayError
from acbb_ros.replay.engine import BATCH_STEPS, ReplayResult, _output_name, replay_bag
from acbb_ros.replay.report import _fmt

# --------------------------------------------------------------------------
# Several bags, in parallel


def expand_bags(paths):
    """Bags named on the command line: bag folders, .mcap/.db3 files, and folders of those."""
    bags = []
    for text in paths:
        path = Path(text)
        if not path.exists():
            raise ReplayError(f'{path}: no such bag (file or folder)')
        if path.is_file() or (path / 'metadata.yaml').exists():
            bags.append(path)
            continue
        mcaps = sorted(path.glob('*.mcap'))
        if mcaps and all(p.name.startswith(f'{path.name}_') for p in mcaps):
            bags.append(path)  # a rosbag2 folder whose metadata.yaml is missing
            continue
        inside = sorted(
            p
            for p in path.iterdir()
            if (p.is_dir() and ((p / 'metadata.yaml').exists() or any(p.glob('*.mcap'))))
            or (p.is_file() and p.suffix in ('.mcap', '.db3'))
        )
        if not inside:
            raise ReplayError(f'{path}: neither a bag nor a folder of bags')
        bags.extend(inside)
    return bags


def _unique_names(bags):
    names, seen = [], {}
    for bag in bags:
        name = _output_name(bag)
        seen[name] = seen.get(name, 0) + 1
        names.append(name if seen[name] == 1 else f'{name}_{seen[name]}')
    return names


_PROGRESS_QUEUE = None


def _worker_init(queue):
    global _PROGRESS_QUEUE
    _PROGRESS_QUEUE = queue


def _replay_job(index, bag, out_dir, settings, topics, namespace, report, batch_steps):
    """One bag in a worker: errors become a result, never an exception across the pool."""
    queue = _PROGRESS_QUEUE

    def progress(fraction):
        if queue is not None:
            queue.put((index, fraction))

    try:
        return _replay_one(
            bag, out_dir, settings, topics, namespace, report, progress, batch_steps
        )
    except Exception as exc:  # noqa: BLE001 - one broken bag must not lose the others' results
        return ReplayResult(
            bag=str(bag), name=Path(out_dir).name, error=f'{type(exc).__name__}: {exc}'
        )


def process_context():
    """Return the multiprocessing context of parallel replays: a preloaded fork server.

    Not a plain fork: the caller may run threads (a ROS context's DDS threads,
    a progress reader), and a child forked while another thread holds a lock
    or is mid-allocation can deadlock or crash (seen: a segmentation fault in
    a worker's garbage collection after ROS tests in the same process). The
    fork server is a fresh single-threaded process that has imported the
    replay once; workers fork from it, so they start as fast as forks.
    """
    import multiprocessing  # here: a one-bag replay needs no processes (~0.01 s of imports)

    context = multiprocessing.get_context('forkserver')
    context.set_forkserver_preload(['acbb_ros.replay.engine'])
    return context


def replay_many(
    bags,
    out,
    settings,
    *,
    topics=None,
    namespace=None,
    jobs=1,
    report=True,
    progress_bar=None,
    batch_steps=BATCH_STEPS,
    scheduler=None,
):
    """Replay ``bags`` into ``out/<name>`` each, ``jobs`` at a time in processes.

    With ``scheduler`` (a dask.distributed scheduler address such as
    ``tcp://127.0.0.1:8786``) the bags run as tasks on that cluster instead
    (``jobs`` is then unused). Returns the results in bag order.

    Raises
    ------
    ConfigError
        ``scheduler`` given without ``distributed`` installed, or no scheduler
        answering at that address.

    """
    names = _unique_names(bags)
    outs = [Path(out) / name for name in names]
    bar = progress_bar
    if scheduler is not None:
        return _replay_on_cluster(
            scheduler, bags, outs, names, settings, topics, namespace, report, bar, batch_steps
        )
    if jobs <= 1 or len(bags) == 1:
        results = []
        for index, (bag, out_dir) in enumerate(zip(bags, outs, strict=True)):

            def progress(fraction, index=index):
                if bar is not None:
                    bar.update((index + fraction) / len(bags), names[index])

            results.append(
                _replay_one(
                    bag, out_dir, settings, topics, namespace, report, progress, batch_steps
                )
            )
        return results

    from concurrent.futures import ProcessPoolExecutor

    context = process_context()
    queue = context.Queue()
    fractions = [0.0] * len(bags)
    stop = threading.Event()

    def drain():
        while not stop.is_set() or not queue.empty():
            try:
                index, fraction = queue.get(timeout=0.1)
            except Exception:  # noqa: BLE001 - queue.Empty, or the queue closing
                continue
            fractions[index] = fraction
            if bar is not None:
                done = sum(f >= 1.0 for f in fractions)
                bar.update(sum(fractions) / len(bags), f'{done}/{len(bags)} bags done')

    reader = threading.Thread(target=drain, daemon=True)
    try:
        with ProcessPoolExecutor(
            max_workers=min(jobs, len(bags)),
            mp_context=context,
            initializer=_worker_init,
            initargs=(queue,),
        ) as pool:
            futures = [
                pool.submit(
                    _replay_job, i, bag, out_dir, settings, topics, namespace, report, batch_steps
                )
                for i, (bag, out_dir) in enumerate(zip(bags, outs, strict=True))
            ]
            reader.start()
            results = [f.result() for f in futures]
    finally:
        stop.set()
        if reader.is_alive():
            reader.join(timeout=2.0)
    return results


#: How long to wait for the scheduler to answer [s]: a local or LAN scheduler answers in
#: well under a second; a few seconds allow for a busy one without hanging on a wrong address.
SCHEDULER_TIMEOUT_S = 10.0


def _replay_on_cluster(
    scheduler, bags, outs, names, settings, topics, namespace, report, bar, batch_steps
):
    """Each bag as one task on the dask.distributed cluster at ``scheduler``; results in order."""
    try:
        from distributed import Client, as_completed
    except ImportError as exc:
        raise ConfigError(
            '--scheduler',
            f'needs the optional dependency distributed (pip install "acbb_ros[fleet]"): {exc}',
        ) from exc
    try:
        client = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(
            '--scheduler', f'no dask scheduler answers at {scheduler}: {exc}'
        ) from exc
    results = [None] * len(bags)
    try:
        futures = {}
        for index, (bag, out_dir) in enumerate(zip(bags, outs, strict=True)):
            future = client.submit(
                _replay_job,
                index,
                str(Path(bag).resolve()),
                str(Path(out_dir).resolve()),
                settings,
                topics,
                namespace,
                report,
                batch_steps,
                pure=False,  # a replay writes files: never skipped as a cached result
                key=f'acbb-replay-{index}-{names[index]}-{uuid.uuid4().hex[:8]}',
            )
            futures[future] = index
        done = 0
        for future in as_completed(futures, loop=client.loop):
            index = futures[future]
            try:
                results[index] = future.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker must not lose the others
                results[index] = ReplayResult(
                    bag=str(bags[index]),
                    name=names[index],
                    error=f'on the cluster: {type(exc).__name__}: {exc}',
                )
            done += 1
            if bar is not None:
                bar.update(done / len(bags), f'{done}/{len(bags)} bags done')
    finally:
        client.close()
    return results


def _replay_one(bag, out_dir, settings, topics, namespace, report, progress, batch_steps):
    """One bag: a bag that cannot be replayed becomes a result with its error."""
    try:
        return replay_bag(
            bag,
            out_dir,
            settings,
            topics=topics,
            namespace=namespace,
            report=report,
            progress=progress,
            batch_steps=batch_steps,
        )
    except (AcbbError, OSError) as exc:
        return ReplayResult(bag=str(bag), name=Path(out_dir).name, error=str(exc))


def _trouble_status(trouble):
    """Return the status column of a replay: 'ok', 'REJECTED: load', 'FAILED: cycles'."""
    if not trouble:
        return 'ok'
    if trouble.startswith('most cycles failed'):
        return 'FAILED: cycles'
    if trouble.startswith('most '):
        return 'REJECTED: ' + trouble[len('most ') :].split(' ', 1)[0]
    return 'FAILED: no predictions'


def summary_table(results):
    """One line per bag, for the console."""
    header = (
        'bag',
        'bag time',
        'predictions',
        'rejected',
        'failures',
        'verdict',
        'fault type',
        'indicator',
        'matched/predicted',
        'x real time',
        'status',
    )
    rows = []
    for r in results:
        if r.error:
            rows.append((r.name, '-', '-', '-', '-', '-', '-', '-', '-', '-', 'ERROR'))
            continue
        v = r.verdict
        if v is None:
            verdict = 'no vibration' if 'vibration' not in r.topics else 'not assessed'
            indicator = frequencies = kind = '-'
        else:
            verdict = v['level']
            kind = v.get('fault_type', 'none')
            indicator = f'{v["indicator"]:.2f}'
            fundamental = {'inner_race': 'BPFI', 'rolling_element': '2xBSF'}.get(
                v.get('hypothesis'), 'BPFO'
            )
            frequencies = (
                f'{fundamental} {_fmt(v["matched_frequency_hz"])}/'
                f'{_fmt(v["predicted_frequency_hz"])} Hz'
            )
        rows.append(
            (
                r.name,
                f'{r.duration_s:.1f} s',
                str(r.predictions),
                str(sum(r.rejected.values())),
                str(r.failures),
                verdict,
                kind,
                indicator,
                frequencies,
                f'{r.speedup:.1f}',
                'DAMAGED' if r.damage else _trouble_status(r.trouble),
            )
        )
    widths = [max(len(str(row[k])) for row in rows + [header]) for k in range(len(header))]
    lines = [
        '  '.join(str(cell).ljust(w) for cell, w in zip(header, widths, strict=True)).rstrip()
    ]
    lines.append('  '.join('-' * w for w in widths))
    lines += [
        '  '.join(str(cell).ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
        for row in rows
    ]
    return '\n'.join(lines)
