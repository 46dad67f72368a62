"""How a run's work is spread over processes and threads, behind two interfaces: a frame
source (whose frames arrive with their prior-free features) and the recording (a consumer of
frame results). :func:`start` opens both as the options ask; :mod:`mvpose.pipeline` only
iterates the one and hands results to the other.

On two cores a run has three parts: reading (or rendering) a frame, extracting its silhouettes
and skin regions and encoding its images as JPEG (about half of the work); relabelling and
fitting it (most of the rest); and logging it to Rerun. Threads cannot run them side by side,
because the fit is many small numpy calls that hold the interpreter lock, and the recorder's
Python side competes for the same lock. So :class:`ProcessSource` runs the first part in a child
process and hands each frame over through a bounded queue, :class:`RemoteRecorder` runs the
:class:`mvpose.record.Recorder` in another, and the main process keeps the fit. Both children
are started with ``spawn`` (no fork of a threaded process).

What crosses a process boundary per frame is small: the full-frame masks of the features are
cropped to their bounding boxes (:class:`Cropped`, rebuilt exactly on arrival; the skin
likelihood map, which nothing after ``skin.detect`` reads, arrives empty), the images are
JPEG bytes (or nothing, when nothing is recorded), and the ground-truth maps stay in the feature
process, which measures the prior-free quality figures there (``Frame.pre_quality``). Results
and recordings are identical to the single-process paths (``tests/test_pipeline.py``).

The children ignore Ctrl-C (the terminal sends it to the whole process group): the main process
stops them, and an interrupted run still ends with a valid recording. Errors opening the source
(a missing file, a bad calibration) come back as the same :class:`mvpose.errors.InputError`,
with its one-line message.
"""
from __future__ import annotations

import collections
import contextlib
import multiprocessing as mp
import os
import pickle
import queue
import signal
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Callable, Iterator

import numpy as np

from .errors import MvposeError
from .sources import extract_frame, make_extractor, open_source, view_pool

#: Frames the child may run ahead of the fit. Bounded, so memory stays flat; deep enough that
#: the first frame's initialisation (several seconds) does not leave the child idle.
DEPTH = 8


# ------------------------------------------------------------------------------------------
# Compact transport of full-frame arrays
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Cropped:
    """A 2D array that equals ``fill`` outside the box ``[y0:y0+h, x0:x0+w]`` (``crop``)."""

    shape: tuple[int, int]
    y0: int
    x0: int
    crop: np.ndarray
    fill: object

    @classmethod
    def of(cls, a: np.ndarray) -> "Cropped | np.ndarray":
        """``a`` cropped to the box of its values other than ``a[0, 0]`` (``a`` itself when that
        does not apply: not 2D, or NaN-filled)."""
        if not isinstance(a, np.ndarray) or a.ndim != 2 or a.size == 0:
            return a
        fill = a[0, 0]
        if a.dtype.kind == "f" and not np.isfinite(fill):
            return a
        nz = a if (a.dtype == np.bool_ and not fill) else (a != fill)
        rows = np.flatnonzero(nz.any(axis=1))
        if rows.size == 0:
            return cls(a.shape, 0, 0, a[:0, :0].copy(), fill.item())
        cols = np.flatnonzero(nz[rows[0]:rows[-1] + 1].any(axis=0))
        y0, y1, x0, x1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
        return cls(a.shape, y0, x0, np.ascontiguousarray(a[y0:y1, x0:x1]), fill.item())

    def full(self) -> np.ndarray:
        """The array again, exactly."""
        if self.fill == 0:
            out = np.zeros(self.shape, self.crop.dtype)
        else:
            out = np.full(self.shape, self.fill, self.crop.dtype)
        h, w = self.crop.shape
        out[self.y0:self.y0 + h, self.x0:self.x0 + w] = self.crop
        return out


def _full(a):
    return a.full() if isinstance(a, Cropped) else a


def pack_view(vf, likelihood: bool = True):
    """A ViewFeatures with its full-frame masks (silhouette, skin, skin likelihood) cropped;
    ``likelihood=False`` leaves the likelihood out (an empty array: the recorder does not log it)."""
    sil = replace(vf.silhouette, mask=Cropped.of(vf.silhouette.mask))
    lk = Cropped.of(vf.skin.likelihood) if likelihood else np.zeros((0, 0), np.float32)
    skin = replace(vf.skin, mask=Cropped.of(vf.skin.mask), likelihood=lk)
    return replace(vf, silhouette=sil, skin=skin)


def unpack_view(vf):
    """The inverse of :func:`pack_view`."""
    sil = replace(vf.silhouette, mask=_full(vf.silhouette.mask))
    skin = replace(vf.skin, mask=_full(vf.skin.mask), likelihood=_full(vf.skin.likelihood))
    return replace(vf, silhouette=sil, skin=skin)


# ------------------------------------------------------------------------------------------
# Messages
# ------------------------------------------------------------------------------------------
@dataclass
class _Header:
    """What the main process needs to know of the source before the first frame."""

    kind: str
    rig: object
    frame_ids: list
    backgrounds: dict | None
    warnings: list
    description: str
    fps: float = 25.0
    fps_source: str = "default"
    videos: dict | None = None
    person_masks: bool = False


@dataclass
class _End:
    """The end of the frames, or the exception that ended them."""

    exc: BaseException | None = None


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a RuntimeError with its type and message."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001
        return RuntimeError(f"{type(exc).__name__}: {exc}")


# ------------------------------------------------------------------------------------------
# Handing frames over a bounded queue (the feature process and the prefetch thread speak the
# same protocol)
# ------------------------------------------------------------------------------------------
def put_until_stopped(q, item, stop, gone=lambda: False) -> bool:
    """Put ``item`` on the bounded queue ``q``, waiting while it is full, until ``stop`` is set
    or ``gone()`` (the reader has disappeared); returns whether it was put."""
    while not stop.is_set() and not gone():
        try:
            q.put(item, timeout=0.1)
            return True
        except queue.Full:
            continue
    return False


def produce(frames, prepare, put, stop, portable: bool = False) -> None:
    """``put(prepare(frame))`` for every frame while ``put`` succeeds and ``stop`` is not set,
    then an :class:`_End`, carrying the exception that ended the frames if one did
    (``portable``: made picklable, for another process)."""
    try:
        for fr in frames:
            if stop.is_set() or not put(prepare(fr)):
                return
        put(_End())
    except BaseException as e:  # noqa: BLE001 - handed to the consumer
        put(_End(_portable(e) if portable else e))


def until_end(get) -> Iterator:
    """The items ``get()`` returns up to the :class:`_End`; raises the exception it carries."""
    while True:
        item = get()
        if isinstance(item, _End):
            if item.exc is not None:
                raise item.exc
            return
        yield item


def _encode_images(images: dict | None, mode: str, pool, skip=()) -> tuple[dict | None, float]:
    """Images as they travel: JPEG (``mode="jpeg"``), raw arrays (``"raw"``) or not at all
    (``"none"``); returns them and the CPU seconds the encoding took. The cameras in ``skip``
    (those whose video the recording carries) travel as None in every mode."""
    if images and skip:
        images = {k: (None if k in skip else v) for k, v in images.items()}
    if not images or mode == "none":
        return ({k: None for k in images} if images else images), 0.0
    if mode == "raw":
        return dict(images), 0.0
    from .io.images import encode_jpeg

    def enc(im):
        t0 = time.thread_time()
        out = encode_jpeg(im) if im is not None else None
        return out, time.thread_time() - t0

    names = list(images)
    res = list(pool.map(enc, [images[n] for n in names])) if pool else [enc(images[n]) for n in names]
    return {n: r[0] for n, r in zip(names, res)}, float(sum(r[1] for r in res))


# ------------------------------------------------------------------------------------------
# The child
# ------------------------------------------------------------------------------------------
def _orphaned(parent: int) -> bool:
    """Whether the main process is gone (killed without a chance to stop its children)."""
    return os.getppid() != parent


def _yield_to_the_fit() -> None:
    """Lower this helper process's scheduling priority: the fit, in the main process, is the
    run's critical path; reading, features and logging run ahead of it in queues and only need
    the CPU time it leaves (on a 2-core machine all three compete)."""
    try:
        os.nice(CHILD_NICENESS)
    except (AttributeError, OSError):  # no nice() here, or not allowed: run as we are
        pass


#: How much nicer the feature and recorder processes are than the main one (see _yield_to_the_fit).
CHILD_NICENESS = 5


def start_child(proc) -> None:
    """Start a spawned child without running the program's main script in it first.

    ``spawn`` runs the parent's ``__main__`` file in every child (as ``__mp_main__``) so that
    what it defines can be unpickled there. Our children run functions of this module and need
    nothing of it; for the ``mvpose`` command that file imports the command line (typer, rich,
    every command's options: ~0.15 CPU-s a child, on the run's critical path at start-up). The
    file is hidden from ``spawn`` while the child starts (a module run with ``python -m`` is
    not re-run by ``spawn`` anyway)."""
    main = sys.modules.get("__main__")
    hide = main is not None and getattr(main, "__spec__", None) is None and "__file__" in vars(main)
    path = vars(main).pop("__file__") if hide else None
    try:
        proc.start()
    finally:
        if hide:
            main.__file__ = path


def _let_go(q, parent: int) -> None:
    """A stopped child's queue at exit: abandoned only when the main process is gone. While it
    lives it drains the queue (:meth:`ProcessSource.close`), so the items already queued are
    written out in full: a child that exited mid-item left half a message in the pipe, and the
    main process's read of it waited for the rest for ever (Ctrl-C hung a run, once in a full
    test run under load). A main process that stops draining terminates the child."""
    if _orphaned(parent):
        q.cancel_join_thread()


def _child(options, q, stop, image_mode: str, threads: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process decides when to stop
    parent = os.getppid()

    def put(item) -> bool:
        if put_until_stopped(q, item, stop, gone=lambda: _orphaned(parent)):
            return True
        _let_go(q, parent)
        return False

    def prepare(fr):
        fr = extract_frame(fr, rig, pool, extract)
        if fr.views:  # the skin likelihood stays here: nothing after skin.detect reads it
            fr.views = [pack_view(v, likelihood=False) for v in fr.views]
        fr.images, enc = _encode_images(fr.images, image_mode, pool, skip=videos)
        if enc:
            fr.seconds["record"] = enc  # JPEG encoding is part of the logging
        fr.cpu = []
        return fr

    source = pool = None
    try:
        from .features.skin import load_default

        source = open_source(options)
        rig = source.rig
        videos = dict(source.videos)  # their frames need not travel: the recording carries the file
        pool = view_pool(threads, len(rig))
        backgrounds, _ = _encode_images(source.backgrounds, image_mode, pool)
        if not put(_Header(source.kind, rig, list(source.frame_ids), backgrounds, list(source.warnings),
                           source.description(), source.fps, source.fps_source, videos, source.person_masks)):
            return
        # Opening the source (a plate from the footage, checks) is the run's critical path, at
        # the main process's priority; the frames after it run ahead of the fit, behind it.
        _yield_to_the_fit()
        extract = make_extractor(source.backgrounds, load_default())
        produce(source.frames(), prepare, put, stop, portable=True)
    except BaseException as e:  # noqa: BLE001 - opening the source failed: handed to the main process
        put(_End(_portable(e)))
    finally:
        if stop.is_set():
            _let_go(q, parent)
        if pool is not None:
            pool.shutdown(wait=False)
        if source is not None:
            source.close()


# ------------------------------------------------------------------------------------------
# The main process's view of it
# ------------------------------------------------------------------------------------------
def available() -> bool:
    """Whether this process may start a child (a daemonic process, such as a Dask or
    multiprocessing pool worker, may not)."""
    return not mp.current_process().daemon


class ProcessSource:
    """A frame source whose frames arrive with their prior-free features, from a child process.

    Has the attributes of the sources in :mod:`mvpose.sources` (``kind``, ``rig``,
    ``frame_ids``, ``backgrounds``, ``warnings``, ``fps``, ``fps_source``, ``videos``, ``description()``,
    ``frames()``, ``close()``).
    ``image_mode``: ``"jpeg"`` (images arrive as :class:`mvpose.io.images.JpegImage`),
    ``"raw"`` or ``"none"`` (no images: nothing is recorded).
    """

    def __init__(self, options, *, image_mode: str = "jpeg", threads: int = 2, depth: int = DEPTH,
                 meanwhile: Callable[[], None] | None = None):
        ctx = mp.get_context("spawn")
        self._q = ctx.Queue(maxsize=max(1, depth))
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=_child, args=(options, self._q, self._stop, image_mode, threads),
                                 name="mvpose-features", daemon=True)
        start_child(self._proc)
        try:
            if meanwhile is not None:  # this process's own start-up, while the child opens the source
                meanwhile()
            head = self._get()
            if isinstance(head, _End):
                raise head.exc if head.exc is not None else MvposeError("the feature process ended before the first frame")
        except BaseException:
            self.close()
            raise
        self.kind = head.kind
        self.rig = head.rig
        self.frame_ids = head.frame_ids
        self.backgrounds = head.backgrounds
        self.warnings = head.warnings
        self._description = head.description
        self.fps = head.fps
        self.fps_source = head.fps_source
        self.videos = head.videos or {}
        self.person_masks = head.person_masks

    def description(self) -> str:
        return self._description

    def _get(self):
        while True:
            try:
                return self._q.get(timeout=0.5)
            except queue.Empty:
                if not self._proc.is_alive():
                    raise MvposeError(f"the feature process died (exit code {self._proc.exitcode})") from None

    def frames(self) -> Iterator:
        for item in until_end(self._get):
            if item.views:
                item.views = [unpack_view(v) for v in item.views]
            yield item

    def close(self) -> None:
        self._stop.set()
        # drain, so that a child blocked on a full queue sees the stop and its last items are
        # written out; on a thread of its own, which waits for the child only: a read can wait
        # for ever on half an item (this thread's own read cut short by Ctrl-C, or a child
        # terminated mid-write -- the pipe's writing end is open here too, so no end of file)
        done = threading.Event()

        def drain():
            while not done.is_set():
                try:
                    self._q.get(timeout=0.05)
                except queue.Empty:
                    pass
                except Exception:  # noqa: BLE001 - a closed or garbled pipe: nothing more to drain
                    return

        reader = threading.Thread(target=drain, name="mvpose-drain", daemon=True)
        reader.start()
        self._proc.join(timeout=10.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=5)
        done.set()
        reader.join(timeout=1.0)
        if not reader.is_alive():  # (a reader stuck on half an item keeps the pipe: it is a daemon)
            self._q.close()
        self._q.cancel_join_thread()


# ------------------------------------------------------------------------------------------
# The recorder in a child process
# ------------------------------------------------------------------------------------------
def _recorder_child(q, results) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process decides when to stop
    _yield_to_the_fit()
    # terminated (the main process died): exit through atexit, which removes the temporary file
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    rec = None
    cpu = 0.0
    parent = os.getppid()

    def get():
        while True:
            try:
                return q.get(timeout=1.0)
            except queue.Empty:
                if _orphaned(parent):  # the main process was killed: exit, removing the temporary file
                    raise SystemExit(1) from None

    try:
        from .record import Recorder  # rerun is imported while the main process opens the source

        name, args, kwargs = get()
        if name != "open":
            return
        rec = Recorder(*args, **kwargs)
        results.put(("ready", None))
        while True:
            name, args, kw = get()
            t0 = time.process_time()  # this process does nothing else: its rerun threads count too
            if name == "log_frame" and kw.get("features"):
                kw["features"] = {c: (unpack_view(v) if v is not None else None) for c, v in kw["features"].items()}
            if name == "sync":
                results.put(("sync", cpu))
                continue
            getattr(rec, name)(*args, **kw)
            cpu += time.process_time() - t0
            if name in ("close", "abort"):
                results.put(("done", cpu))
                return
    except BaseException as e:  # noqa: BLE001 - handed to the main process
        with contextlib.suppress(Exception):
            if rec is not None:
                rec.abort(keep=False)
        results.put(("error", _portable(e)))


class RemoteRecorder:
    """:class:`mvpose.record.Recorder` in a child process: started first (it imports rerun
    meanwhile), then :meth:`open` with the Recorder's arguments.

    The logging calls (``log_setup``, ``log_frame``, ``log_take_skeleton``, ``log_summary``) are queued and return at
    once (at most ``depth`` wait); :meth:`sync` waits until the child has logged everything
    queued and returns the CPU seconds it has spent logging; :meth:`close` and :meth:`abort`
    wait for the file to be finished (and renamed onto its target) and raise what went wrong
    in the child.
    """

    def __init__(self, *, depth: int = 3):
        ctx = mp.get_context("spawn")
        self._q = ctx.Queue(maxsize=max(1, depth))
        self._results = ctx.Queue()
        self._proc = ctx.Process(target=_recorder_child, args=(self._q, self._results),
                                 name="mvpose-record", daemon=True)
        start_child(self._proc)
        self._finished = False
        self._error: BaseException | None = None  # the child's error, raised again by every later call

    def open(self, rig, **kwargs) -> "RemoteRecorder":
        """Create the child's Recorder (``Recorder(rig, **kwargs)``); returns self at once (the
        child may still be importing rerun): an error surfaces at the next call."""
        try:
            self._send("open", rig, **kwargs)
        except BaseException:
            self.discard()
            raise
        return self

    def _check(self) -> None:
        """Raise the child's error if it has reported one (without waiting)."""
        while True:
            try:
                got, value = self._results.get_nowait()
            except queue.Empty:
                return
            if got == "error":
                self._fail(value)
                raise value

    def discard(self) -> None:
        """Stop the child without a recording (before :meth:`open`, or after a failure)."""
        self._finished = True
        self._kill()

    def _expect(self, kind: str):
        while True:
            try:
                got, value = self._results.get(timeout=0.5)
            except queue.Empty:
                if not self._proc.is_alive():
                    raise MvposeError(f"the recorder process died (exit code {self._proc.exitcode})") from None
                continue
            if got == "error":
                self._fail(value)
                raise value
            if got == kind:
                return value

    def _send(self, name: str, *args, **kw) -> None:
        if self._finished:
            # the child's own error first: another thread's call (the recording thread logs
            # frames while this one syncs) may have been the one that received it
            raise self._error if self._error is not None else MvposeError("the recorder is closed")
        self._check()
        while True:
            try:
                self._q.put((name, args, kw), timeout=0.5)
                return
            except queue.Full:
                if not self._proc.is_alive():
                    self._expect("never")  # raises the child's error, or that it died

    def log_setup(self, *args, **kw) -> None:
        self._send("log_setup", *args, **kw)

    def log_frame(self, frame: int, images=None, features=None, **kw) -> None:
        if features:
            features = {c: (pack_view(v, likelihood=False) if v is not None else None) for c, v in features.items()}
        self._send("log_frame", frame, images, features=features, **kw)

    def log_summary(self, *args, **kw) -> None:
        self._send("log_summary", *args, **kw)

    def log_take_skeleton(self, *args, **kw) -> None:
        self._send("log_take_skeleton", *args, **kw)

    def sync(self) -> float:
        """Wait until everything queued is logged; the child's logging CPU seconds so far."""
        self._send("sync")
        return float(self._expect("sync"))

    def _fail(self, error: BaseException | None = None) -> None:
        """The child reported an error and ends: release it and the queue (whose feeder thread
        would otherwise wait at exit for a reader that is gone)."""
        self._error = error if error is not None else self._error
        self._finished = True
        self._proc.join(timeout=5)
        self._kill()

    def _end(self, name: str, *args) -> None:
        if self._finished:
            self._kill()
            return
        try:
            self._send(name, *args)
            self._expect("done")
        finally:
            self._finished = True
            self._proc.join(timeout=30)
            self._kill()

    def close(self) -> None:
        """Flush; with ``save``, the finished file is renamed onto the target."""
        self._end("close")

    def abort(self, keep: bool = True) -> None:
        """As :meth:`mvpose.record.Recorder.abort`."""
        self._end("abort", keep)

    def _kill(self) -> None:
        if self._proc.is_alive():
            self._proc.terminate()  # its SIGTERM handler removes the temporary file
            self._proc.join(timeout=5)
        self._q.close()
        self._q.cancel_join_thread()


# ------------------------------------------------------------------------------------------
# The feature extraction in this process: a prefetch thread, or one thing after another
# ------------------------------------------------------------------------------------------
class LocalSource:
    """A source of :mod:`mvpose.sources` whose frames arrive with their prior-free features,
    extracted in this process: one frame ahead on a prefetch thread with the views side by side
    (``prefetch=True``), or in turn on the caller's thread (the unoptimised path)."""

    def __init__(self, options, *, prefetch: bool = True, depth: int = 2):
        from .features.skin import load_default

        self._source = open_source(options)
        for name in ("kind", "rig", "frame_ids", "backgrounds", "warnings", "description", "fps", "fps_source", "videos",
                     "person_masks"):
            setattr(self, name, getattr(self._source, name))
        self._prefetch, self._depth = prefetch, depth
        self._pool = view_pool(options.threads, len(self.rig)) if prefetch else None
        self._extract = make_extractor(self._source.backgrounds, load_default())
        self._stop = threading.Event()

    def frames(self) -> Iterator:
        if not self._prefetch:
            for fr in self._source.frames():
                yield extract_frame(fr, self.rig, None, self._extract)
            return
        # OpenCV and numpy release the GIL: reading and extracting frame t+1 overlap the fit of t.
        # At most ``depth`` frames wait in the queue, so memory stays flat.
        q: queue.Queue = queue.Queue(maxsize=self._depth)
        th = threading.Thread(target=produce, name="mvpose-prefetch", daemon=True,
                              args=(self._source.frames(), lambda fr: extract_frame(fr, self.rig, self._pool, self._extract),
                                    lambda item: put_until_stopped(q, item, self._stop), self._stop))
        th.start()
        try:
            yield from until_end(q.get)
        finally:
            self._stop.set()
            th.join(timeout=30)

    def close(self) -> None:
        self._stop.set()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
        self._source.close()


# ------------------------------------------------------------------------------------------
# The recording as a consumer of frame results
# ------------------------------------------------------------------------------------------
class Recording:
    """The Rerun recording of a run, fed one frame result at a time (:meth:`add`).

    Every call to the recorder (a :class:`mvpose.record.Recorder` here, or a
    :class:`RemoteRecorder`) runs on one background thread, in order, at most two frames
    behind, so that logging overlaps the fit; consumers given to :meth:`scores` run on that
    thread just before each frame is logged (the feature-quality scoring, off the fit's path).
    The CPU seconds spent logging are :meth:`wait`'s answer.
    """

    def __init__(self, recorder, detail=None):
        self.recorder = recorder
        self.detail = detail  # what the recording shows (mvpose.options.Detail); None: nothing
        self._added = 0
        self.before: list = []
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="mvpose-record")
        self._futures: collections.deque = collections.deque()
        self._cpu = 0.0

    def scores(self, consumer):
        """Run ``consumer.add(result)`` on the recorder's thread before each frame is logged;
        returns the consumer."""
        self.before.append(consumer)
        return consumer

    def setup(self, rig, backgrounds) -> None:
        self._pool.submit(self.recorder.log_setup, rig, backgrounds).result()

    def _log(self, result, samples: bool) -> None:
        for c in self.before:
            c.add(result)
        c0 = time.thread_time()
        if samples:  # the kept fit's bone samples, which the recording shows for this frame
            from .fit.stages import with_samples

            result.fit = with_samples(result.fit)
        self.recorder.log_frame(result.frame, result.images, features=result.features, fit=result.fit,
                                skeleton=result.skeleton, gt_joints=result.gt_joints, errors_mm=result.errors_mm,
                                failed=result.error, warnings=result.warnings,
                                floor=result.floor)
        self._cpu += time.thread_time() - c0  # CPU seconds on the recorder's thread

    def add(self, result) -> None:
        # The recorder shows a frame's bone samples with its searches (Detail.searches, the
        # same rule and count as mvpose.record.Recorder.log_frame's); a frame whose samples it
        # does not show lets go of what would compute them (the frame's maps) at once.
        index, self._added = self._added, self._added + 1
        samples = False
        if result.fit is not None:
            samples = self.detail is not None and self.detail.searches(index, flagged=bool(result.fit.warnings))
            if not samples:
                from .fit.stages import without_samples

                without_samples(result.fit)
        self._futures.append(self._pool.submit(self._log, result, samples))
        while len(self._futures) > 2:  # bounded: memory stays flat
            self._futures.popleft().result()

    def wait(self) -> float:
        """Wait until every frame is logged; the CPU seconds spent logging (with the recorder
        process, all of its CPU seconds)."""
        try:
            while self._futures:
                self._futures.popleft().result()
            if isinstance(self.recorder, RemoteRecorder):  # and the recorder process's, once all is logged
                return self._cpu + self._pool.submit(self.recorder.sync).result()
            return self._cpu
        except BaseException:
            self.abort()
            raise

    def take_skeleton(self, kind: str, frames, joints, errors_mean_mm=None) -> None:
        """Log a skeleton of the whole take (``kind``: ``fused``, ``filtered``;
        :meth:`mvpose.record.Recorder.log_take_skeleton`) once every frame is logged
        (``errors_mean_mm``: frame -> mean error, mm)."""
        self._pool.submit(self.recorder.log_take_skeleton, kind, frames, joints, errors_mean_mm).result()

    def finish(self, summary: dict, table_text: str, interrupted: bool) -> None:
        """Log the summary and close the file (as :meth:`abort` does, when interrupted)."""
        def finish():
            self.recorder.log_summary(summary, table_text)
            self.recorder.abort() if interrupted else self.recorder.close()

        try:
            self._pool.submit(finish).result()
        except BaseException:
            self._pool.submit(self.recorder.abort).result()
            raise
        finally:
            self._pool.shutdown()

    def abort(self, keep: bool = True) -> None:
        """The run cannot go on: the frames so far become a valid file (``keep``) or none is left."""
        self._pool.submit(self.recorder.abort, keep=keep).result()
        self._pool.shutdown()


def start(options, description: Callable, meanwhile: Callable[[], None] | None = None) -> tuple:
    """Open a run's frame source and its recording, as ``options`` ask: returns
    ``(source, recording)``, the recording set up (static data logged).

    With ``parallel`` and ``feature_process`` (and a process that may start children), reading
    and the prior-free features run in a child process (:class:`ProcessSource`) and so does the
    recorder (:class:`RemoteRecorder`, started first: it imports rerun while the source opens);
    with ``parallel`` alone on a prefetch thread; otherwise on this thread.
    ``description(source)`` gives the recording's description document; ``meanwhile()`` is
    called once, while a child process opens the source (or first, without one).
    """
    in_child = options.parallel and options.feature_process and available()
    remote = RemoteRecorder() if in_child and options.recorded else None
    try:
        if in_child:
            image_mode = ("raw" if options.raw_images else "jpeg") if options.recorded else "none"
            source = ProcessSource(options, threads=options.threads, image_mode=image_mode, meanwhile=meanwhile)
        else:
            if meanwhile is not None:
                meanwhile()
            source = LocalSource(options, prefetch=options.parallel)
    except BaseException:
        if remote is not None:
            remote.discard()
        raise
    try:
        kw = dict(save=options.save, connect=options.connect, spawn=options.spawn, raw_images=options.raw_images,
                  recording_id=options.recording_id, description_md=description(source),
                  log_search=options.log_search, fps=source.fps, videos=source.videos, detail=options.detail)
        if remote is not None:
            recorder = remote.open(source.rig, **kw)
        else:  # rerun is imported only where it is needed
            from .record import Recorder

            recorder = Recorder(source.rig, **kw)
    except BaseException:
        source.close()
        raise
    from .options import DETAIL_LEVELS

    recording = Recording(recorder, DETAIL_LEVELS[options.detail] if options.recorded else None)
    recording.setup(source.rig, source.backgrounds)
    return source, recording
