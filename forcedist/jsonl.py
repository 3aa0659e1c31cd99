"""``stanceplan solve --batch``: JSON Lines in, JSON Lines out, streamed and vectorised.

The contract, one output line per input line: for input line n (1-based; a last line without a
final newline counts, a line ends at ``\\n`` and a trailing ``\\r`` is ignored) the output's line
n is either the result object of ``stanceplan solve`` for that line's problem plus ``"line": n``,
or ``{"error": "<message>", "line": n}`` when the line is blank, not UTF-8, longer than
:data:`MAX_LINE_BYTES`, not JSON, not a valid problem (the messages of
:mod:`forcedist.problem_format` and :class:`forcedist.problem.Contact`), or its solve failed.
What happens on one line never changes another line's output. Every output line is strict JSON
(no ``NaN``/``Infinity`` tokens: non-finite numbers are null).

Streaming: :func:`solve_stream` reads bytes, one line at a time, in chunks of at most
``chunk_lines`` lines and ``chunk_bytes`` bytes, and writes and flushes each chunk's output
before it reads the next, so memory is bounded by the chunk, not by the file, and results
appear while a long file is still being read.

Vectorised: the problems of a chunk are grouped by contact count k and each group goes to one
call of a group solver (for the exact method :func:`exact_rows`: k = 3 one
:func:`forcedist.exact_vector.solve_vector` call per chunk; k >= 4, groups of at least
:data:`MIN_INTERIOR_GROUP` lines, one :func:`forcedist.interior.solve_interior` call for the
lines without force limits and one for those with them, :func:`interior_rows`). Lines the group
solver does not answer, and all lines of a group whose call raised, are solved one at a time by
the single-line solver, so an exception stays on the line that caused it. (For k = 3 that is
the fastest certified path for them: about 1 three-contact line in 1,000 of the hard family,
which the plain-float kernel of :mod:`forcedist.exact_scalar` then mostly certifies in ~1 ms; a
batched interior stage on them cost more than it saved: at a few lines per chunk the vectorised
interior kernel costs what it costs at N = 1, ~0.1 s, and its answers are not solve_exact's.)
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import time
from collections.abc import Callable, Iterator, Sequence
from typing import BinaryIO, NamedTuple, TextIO

import numpy as np

from forcedist.errors import StanceplanError
from forcedist.problem_format import ProblemRecord, loads_problem
from forcedist.result import json_ready

__all__ = [
    "CHUNK_BYTES",
    "CHUNK_LINES",
    "MAX_LINE_BYTES",
    "MIN_INTERIOR_GROUP",
    "BatchSummary",
    "exact_rows",
    "interior_rows",
    "read_chunks",
    "solve_stream",
]

_log = logging.getLogger(__name__)

#: Longest accepted line in bytes (16 MiB: a 10,000-contact problem is ~1.5 MB). Longer lines
#: are skipped to their end without being kept in memory and answered with an error object.
MAX_LINE_BYTES = 16 * 2**20
#: Default chunk: at most this many lines ...
CHUNK_LINES = 4096
#: ... and at most about this many bytes of input.
CHUNK_BYTES = 8 * 2**20

#: A single-line solver: a checked problem -> the result object of ``stanceplan solve``.
LineSolver = Callable[[ProblemRecord], dict]
#: A group solver: problems with the same contact count -> one result object per problem, or
#: None where the single-line solver must answer.
GroupSolver = Callable[[Sequence[ProblemRecord]], list]
#: A progress callback: (lines done, input bytes done).
Progress = Callable[[int, int], None]


class BatchSummary(NamedTuple):
    """What :func:`solve_stream` did, with its time split.

    The split is in CPU seconds of this process (``time.process_time``: on a busy machine the
    wall clock also counts other processes' turns); ``wall_seconds`` is the whole run.

    Attributes:
        lines: input lines (= output lines).
        errors: lines answered with an error object.
        grouped: lines answered by the group solver.
        parse_seconds: reading, UTF-8 decoding, JSON decoding and checking the problems (CPU).
        solve_seconds: the group and single-line solvers (CPU).
        write_seconds: serialising the results to JSON and writing them (CPU).
        wall_seconds: wall-clock time of the whole run.
    """

    lines: int
    errors: int
    grouped: int
    parse_seconds: float
    solve_seconds: float
    write_seconds: float
    wall_seconds: float


class _LineError(NamedTuple):
    message: str


def _lines(source: BinaryIO, max_line_bytes: int) -> Iterator[bytes | _LineError]:
    """The lines of a binary stream one at a time (bounded ``readline``); a line longer than
    ``max_line_bytes`` is read to its end in pieces, dropped, and given as a _LineError."""
    while True:
        raw = source.readline(max_line_bytes + 1)
        if not raw:
            return
        if len(raw) > max_line_bytes and not raw.endswith(b"\n"):
            size = len(raw)
            while True:
                rest = source.readline(2**20)
                size += len(rest)
                if not rest or rest.endswith(b"\n"):
                    break
            yield _LineError(
                f"line too long: {size} bytes or more, at most {max_line_bytes} bytes allowed"
            )
        else:
            yield raw


def read_chunks(
    source: BinaryIO,
    chunk_lines: int = CHUNK_LINES,
    chunk_bytes: int = CHUNK_BYTES,
    max_line_bytes: int = MAX_LINE_BYTES,
) -> Iterator[list]:
    """Consecutive chunks of the lines of ``source`` (bytes, or a marker for a line too long),
    each of at most ``chunk_lines`` lines and about ``chunk_bytes`` bytes; lazily: a chunk is
    read only when the previous one has been consumed."""
    chunk: list = []
    size = 0
    for line in _lines(source, max_line_bytes):
        chunk.append(line)
        size += len(line) if isinstance(line, bytes) else 0
        if len(chunk) >= chunk_lines or size >= chunk_bytes:
            yield chunk
            chunk, size = [], 0
    if chunk:
        yield chunk


def _parse_line(raw: bytes | _LineError, first: bool) -> ProblemRecord:
    """One input line -> its checked problem, or a StanceplanError with the line's message."""
    from forcedist.errors import ProblemFormatError

    if isinstance(raw, _LineError):
        raise ProblemFormatError(raw.message)
    try:
        text = raw.decode("utf-8-sig" if first else "utf-8")
    except UnicodeDecodeError as e:
        raise ProblemFormatError(
            f"not UTF-8 text: {e.reason} (byte 0x{raw[e.start]:02x} at column {e.start + 1})"
        ) from e
    if not text.strip():
        raise ProblemFormatError("blank line (one JSON problem per line expected)")
    return loads_problem(text)


def _error(e: BaseException, record: ProblemRecord | None = None) -> dict:
    """The error object of a failed line (StanceplanError: its message; else named as an
    internal error, the traceback logged at INFO level, i.e. shown with ``-v``)."""
    if isinstance(e, StanceplanError):
        return {"error": str(e)}
    if isinstance(e, MemoryError):
        size = f"{record.num_contacts} contacts" if record is not None else "this problem"
        return {"error": f"out of memory while solving ({size})"}
    _log.info("internal error on a batch line", exc_info=e)
    return {"error": f"internal error: {type(e).__name__}: {e}"}


_ENCODER = json.JSONEncoder(allow_nan=False)  # one encoder for every line (no per-call setup)


def _dumps(obj: dict) -> str:
    """Strict JSON of one output object on one line (``allow_nan=False`` as the last guard)."""
    try:
        return _ENCODER.encode(obj)
    except (TypeError, ValueError):
        pass
    try:
        return _ENCODER.encode(json_ready(obj))
    except (TypeError, ValueError) as e:
        line = obj.get("line")
        return json.dumps({"error": f"internal error: result is not JSON data: {e}", "line": line})


def solve_stream(
    source: BinaryIO,
    sink: TextIO,
    solve_one: LineSolver,
    solve_group: GroupSolver | None = None,
    *,
    chunk_lines: int = CHUNK_LINES,
    chunk_bytes: int = CHUNK_BYTES,
    max_line_bytes: int = MAX_LINE_BYTES,
    progress: Progress | None = None,
) -> BatchSummary:
    """Answer every line of ``source`` on ``sink`` (the module docstring's contract).

    Args:
        source: the input, a binary stream (``open(path, "rb")``, ``sys.stdin.buffer``).
        sink: the output text stream; written and flushed once per chunk.
        solve_one: the single-line solver (raises a StanceplanError for a bad problem).
        solve_group: optional group solver for problems of one contact count (None entries
            and a raised exception fall back to ``solve_one`` line by line).
        chunk_lines, chunk_bytes, max_line_bytes: the streaming bounds.
        progress: called after every chunk with (lines done, input bytes done).
    """
    number = 0
    errors = grouped = 0
    bytes_done = 0
    t_parse = t_solve = t_write = 0.0
    clock = time.process_time
    wall = time.perf_counter()
    start = clock()
    for chunk in read_chunks(source, chunk_lines, chunk_bytes, max_line_bytes):
        t0 = start
        outputs: list[dict | None] = [None] * len(chunk)
        records: list[ProblemRecord | None] = [None] * len(chunk)
        for j, raw in enumerate(chunk):
            if isinstance(raw, bytes):
                bytes_done += len(raw)
            try:
                records[j] = _parse_line(raw, number + j == 0)
            except StanceplanError as e:
                outputs[j] = _error(e)
        t1 = clock()
        todo = [j for j in range(len(chunk)) if outputs[j] is None]
        if solve_group is not None and todo:
            by_k: dict[int, list[int]] = {}
            for j in todo:
                by_k.setdefault(records[j].num_contacts, []).append(j)
            for indices in by_k.values():
                try:
                    answers = solve_group([records[j] for j in indices])
                except Exception as e:  # the group falls back to one line at a time
                    _log.info(
                        "group solver failed on %d lines (%s: %s); solving them one by one",
                        len(indices),
                        type(e).__name__,
                        e,
                        exc_info=_log.isEnabledFor(logging.DEBUG),
                    )
                    continue
                for j, answer in zip(indices, answers, strict=True):
                    if answer is not None:
                        outputs[j] = answer
                        grouped += 1
        for j in todo:
            if outputs[j] is None:
                try:
                    outputs[j] = solve_one(records[j])
                except Exception as e:
                    outputs[j] = _error(e, records[j])
        t2 = clock()
        lines = []
        for j, out in enumerate(outputs):
            if "error" in out:
                errors += 1
            out["line"] = number + j + 1
            lines.append(_dumps(out))
        sink.write("\n".join(lines))
        sink.write("\n")
        sink.flush()
        number += len(chunk)
        start = clock()
        t_parse += t1 - t0
        t_solve += t2 - t1
        t_write += start - t2
        if progress is not None:
            progress(number, bytes_done)
    wall = time.perf_counter() - wall
    return BatchSummary(number, errors, grouped, t_parse, t_solve, t_write, wall)


# -- the exact method's group solver -------------------------------------------------------------


def _stack(records: Sequence[ProblemRecord]) -> dict[str, np.ndarray]:
    """The stacked arrays of same-k problems: positions, normals (N, k, 3); mu, priorities
    (N, k); force, moment (N, 3); ``simple`` (N,) bool: no max_force and no force limits.

    Built by ``np.fromiter`` over the flattened floats (about half the time of ``np.array`` on
    the nested lists)."""
    n = len(records)
    k = records[0].num_contacts
    flat = itertools.chain.from_iterable

    def stacked(values, *shape):
        return np.fromiter(values, float, count=math.prod(shape)).reshape(shape)

    return {
        "positions": stacked(flat(flat(r.positions for r in records)), n, k, 3),
        "normals": stacked(flat(flat(r.normals for r in records)), n, k, 3),
        "mu": stacked(flat(r.mu for r in records), n, k),
        "priorities": stacked(flat(r.priorities for r in records), n, k),
        "force": stacked(flat(r.force for r in records), n, 3),
        "moment": stacked(flat(r.moment for r in records), n, 3),
        "simple": np.fromiter(
            (r.limits is None and r.max_forces.count(None) == k for r in records), bool, count=n
        ),
    }


def _plane_margin_ok(positions: np.ndarray) -> np.ndarray:
    """(N,) True where three contact points are clearly not coincident or collinear: 100x
    inside the tests of ContactProblem.require_contact_plane and of solve_batch's validation
    (the stances near them are left to the single-line path, which names the problem)."""
    r1, r2, r3 = positions[:, 0], positions[:, 1], positions[:, 2]
    edges = np.linalg.norm(np.stack([r2 - r1, r3 - r2, r1 - r3], axis=1), axis=-1)
    longest = np.max(edges, axis=-1)
    area2 = np.linalg.norm(np.cross(r2 - r1, r3 - r1), axis=-1)
    with np.errstate(all="ignore"):
        return (np.min(edges, axis=-1) > 1e-10 * np.maximum(longest, 1.0)) & (
            area2 > 1e-10 * longest**2
        )


def _components(positions: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """The nine force components of Section 3.2 (order F_C1a, F_C1g, F_C1d, F_C2a, F_C2b,
    F_C2d, F_C3b, F_C3g, F_C3d) of N three-contact stances: each F_Ci resolved in the basis of
    the two triangle edges through C_i and the plane normal e_delta
    (:mod:`forcedist.component_frame`), shape (N, 9)."""
    r1, r2, r3 = positions[:, 0], positions[:, 1], positions[:, 2]

    def unit(v):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    e_a, e_b, e_g = unit(r2 - r1), unit(r3 - r2), unit(r1 - r3)
    e_d = unit(np.cross(r2 - r1, r3 - r1))
    bases = np.stack(
        [
            np.stack([e_a, e_g, e_d], axis=-1),
            np.stack([e_a, e_b, e_d], axis=-1),
            np.stack([e_b, e_g, e_d], axis=-1),
        ],
        axis=1,
    )
    return np.linalg.solve(bases, forces[..., None])[..., 0].reshape(-1, 9)


_COMPONENTS = ("F_C1a", "F_C1g", "F_C1d", "F_C2a", "F_C2b", "F_C2d", "F_C3b", "F_C3g", "F_C3d")


#: Groups of fewer k >= 4 lines than this are left to ``solve_exact`` one by one: the cost per line
#: of :func:`interior_rows` (the kernel plus ~0.5 ms a row of problem building and certificate
#: checks) falls with the group size N and crosses ``solve_exact``'s at N ~ 12 for k = 4, ~8 for
#: k = 6 and 8. Measured (CPU ms per line, hard family, plain stances, single-threaded BLAS, load
#: ~5 on 2 cores): k = 4: solve_exact 11.6, N = 4 / 8 / 12 / 16 / 32 / 96: 16.9 / 12.9 / 11.0 /
#: 9.8 / 6.8 / 5.1; k = 6: 18.5 vs 26.0 / 20.2 / 15.9 / 14.5 / 10.9 / 8.0; k = 8: 29.2 vs 29.4 /
#: 22.9 / 21.5 / 18.5 / 12.5 / 8.9 (the standard family alike).
MIN_INTERIOR_GROUP = 12


def exact_rows(records: Sequence[ProblemRecord], opening: str = "angle") -> list[dict | None]:
    """The exact method on problems of one contact count k, vectorised: k = 3 by
    :func:`_three_rows`, k >= 4 by :func:`interior_rows`; one result object per problem (what
    :func:`forcedist.exact.solve_exact` would give, ``to_dict()``) or None where the caller must
    solve the line with ``solve_exact``."""
    if not records:
        return []
    if records[0].num_contacts == 3:
        return _three_rows(records, opening)
    return interior_rows(records, opening)


def interior_rows(records: Sequence[ProblemRecord], opening: str = "angle") -> list[dict | None]:
    """Problems of one contact count k >= 4 by ONE call of the vectorised conic interior point
    kernel (:func:`forcedist.interior.solve_interior`) per kind of line, each row turned into the
    result :func:`forcedist.exact.solve_exact` would give (``to_dict()``), None for the lines
    left to it.

    ``solve_exact`` on such a stance (in units where load and priorities are O(1)): without force
    limits, every mu_i > 0: the s* = 0 test (forces along the normals carry the load,
    :func:`forcedist.exact._zero_opening`), else the interior kernel (cables, mu_i = 0, straight
    to it); with a ``max_force`` or linear limits G_i F_i <= b_i: the s* = 0 test of the
    relaxation without limits (its forces inside the limits: the optimum), else the kernel with
    the limit rows (``extras["limits"] = "interior"``). Here the same steps, the s* = 0 tests
    per line (they are cheap, ~0.1 ms) by the same functions, and the kernel once for the
    unlimited lines and once for the limited ones of the group (the limit rows padded to a
    common count m with zero rows, bound 1, as :meth:`ContactProblem.limit_rows` pads); every
    row is re-certified by :func:`forcedist.exact.interior_result` (the checks of
    :func:`forcedist.exact.verify_certificate` in the problem's units) exactly as the
    single-stance call is. The results' keys are those of ``solve_exact``'s vectorised-kernel
    answer: for 4..12 contacts ``solve_exact`` itself first tries the plain-float form of the
    same kernel (:mod:`forcedist.interior_scalar`, ``extras["kernel"] = "scalar"``), so the
    same certified optimum s* is found by another code path (s* agree to the certificates'
    tolerance, 1e-7 relative; forces may differ where the optimal forces are not unique). Where
    that plain-float form declines a stance (a few in a hundred with cables and limits),
    ``solve_exact`` goes on to the general conic path or the limits' relaxation instead of the
    vectorised kernel at N = 1 (slow there), so a grouped line may carry the kernel's certified
    answer where the same line alone carries the general path's: the same verdict and s*, other
    route extras (``solver``, ``limits``, ``conic_solves``).

    Left to ``solve_exact`` (None): groups of fewer than :data:`MIN_INTERIOR_GROUP` lines (one by
    one is faster there); lines :class:`~forcedist.problem.ContactProblem` refuses (so that the
    single path names the error); zero loads; loads or priorities ``solve_exact`` rescales
    (:func:`forcedist.units.normalised` not the identity, or a PriorityError); rows the kernel
    leaves undecided or whose certificate fails its check (``solve_exact`` then takes its
    further paths: the general conic path and its polish, the limits' relaxation cases).
    """
    from forcedist.exact import (
        LIMIT_TOL,
        _relaxation_answers,
        _tagged,
        _zero_opening,
        interior_result,
    )
    from forcedist.opening import check_opening
    from forcedist.problem import ContactProblem
    from forcedist.units import normalised

    opening_ = check_opening(opening)
    n = len(records)
    out: list[dict | None] = [None] * n
    if n < MIN_INTERIOR_GROUP or records[0].num_contacts < 4:
        return out
    taken: list[tuple[int, ContactProblem]] = []
    for j, record in enumerate(records):
        try:
            problem = ContactProblem.from_record(record)
            if normalised(problem)[0] is not problem:
                continue
        except StanceplanError:
            continue
        if np.any(problem.force != 0) or np.any(problem.moment != 0):
            taken.append((j, problem))
    if not taken:
        return out
    zero_ok = _zero_candidates([p for _, p in taken])
    free_rows: list[tuple[int, ContactProblem]] = []
    limited_rows: list[tuple[int, ContactProblem]] = []
    for (j, problem), maybe_zero in zip(taken, zero_ok.tolist(), strict=True):
        friction = maybe_zero and bool(np.all(problem.mu > 0))
        if problem.has_limits:
            if friction:
                free = problem.without_limits()
                zero = _zero_opening(free, opening_)
                if zero is not None:
                    tol = LIMIT_TOL * max(problem.load_scale, 1e-300)
                    answer = _relaxation_answers(problem, zero, tol)
                    if answer is not None:
                        out[j] = _finished(problem, answer)
                        continue
            limited_rows.append((j, problem))
        else:
            if friction:
                zero = _zero_opening(problem, opening_)
                if zero is not None:
                    out[j] = _finished(problem, zero)
                    continue
            free_rows.append((j, problem))
    for group, limited in ((free_rows, False), (limited_rows, True)):
        if not group:
            continue
        sol = _interior_group([p for _, p in group], opening_, limited)
        for i, (j, problem) in enumerate(group):
            result = interior_result(problem, sol, i, opening_)
            if result is not None:
                out[j] = _finished(problem, _tagged(result, "interior") if limited else result)
    return out


def _zero_candidates(problems: Sequence) -> np.ndarray:
    """(N,) bool: the s* = 0 test of :func:`forcedist.exact._zero_opening` (forces along the
    normals carry the load, in the units of :func:`forcedist.units.scale_stances`) on all
    ``problems`` at once; the same arithmetic per stance (numpy's stacked SVD loops over the
    stances), so a False row is one ``_zero_opening`` declines, and a True row is then built by
    ``_zero_opening`` itself."""
    from forcedist.units import scale_stances
    from forcedist.zero_opening import normal_only_solution

    positions = np.stack([p.positions for p in problems])
    normals = np.stack([p.normals for p in problems])
    force = np.stack([p.force for p in problems])
    moment = np.stack([p.moment for p in problems])
    pos_s, _F, _M, w_s, _c, _l, _load = scale_stances(positions, force, moment)
    with np.errstate(all="ignore"):
        ok, _lam = normal_only_solution(pos_s, normals, w_s)
    return ok


def _interior_group(problems: Sequence, opening: str, limited: bool):
    """One :func:`forcedist.interior.solve_interior` call on same-k problems (their limit rows
    padded to a common count when ``limited``)."""
    from forcedist.interior import solve_interior

    arrays = [
        np.stack([getattr(p, name) for p in problems])
        for name in ("positions", "normals", "mu", "priorities", "force", "moment")
    ]
    G = b = None
    if limited:
        m = max(p.limit_rows()[0].shape[1] for p in problems)
        rows = [p.limit_rows(m) for p in problems]
        G = np.stack([r[0] for r in rows])
        b = np.stack([r[1] for r in rows])
    with np.errstate(all="ignore"):
        return solve_interior(*arrays, opening, G, b)


def _finished(problem, result) -> dict:
    """``solve_exact``'s last step on a result of its dispatch (its certified verdict,
    :func:`forcedist.exact._with_verdict`), as the JSON object."""
    from forcedist.exact import _with_verdict

    return _with_verdict(problem, result).to_dict()


def _three_rows(records: Sequence[ProblemRecord], opening: str = "angle") -> list[dict | None]:
    """The exact method on problems of three contacts, vectorised: one
    :func:`forcedist.exact_vector.solve_vector` call (the vectorised dual Newton, KKT or
    separating-wrench certificates; no interior or general stage: the stances it leaves are
    solved one at a time by the caller with ``solve_exact``, whose plain-float kernel takes most
    of them), each stance it decides turned into the object :func:`forcedist.exact.solve_exact`
    would give (``to_dict()``), None for the rest.

    Left to ``solve_exact`` (None): k != 3 (for k >= 4 today's single-stance path, the conic
    interior point kernel, :func:`forcedist.exact.solve_interior_one`, and the batch path differ
    in their answers' extras, and the stances the batch fast path leaves would be
    solved twice); stances with a cable (mu = 0), a ``max_force`` or linear force limits
    (``force_limits``: solve_exact solves them one at a time); stances :class:`Contact` would refuse
    (mu < 0, priority <= 0, max_force <= 0, a normal shorter than 1e-12) or whose three points
    are near-coincident or near-collinear (so that the single path names the error); zero
    loads; loads or priorities that solve_exact rescales (:func:`forcedist.units.unit_factors`
    not 1) and priorities spanning more than :data:`forcedist.units.PRIORITY_RATIO_MAX` (a
    PriorityError on that line only); stances the vectorised kernel leaves undecided. For the
    rest the object has:

    * ``opening_scale`` s* = U(f) = max_i sigma_i(F_i) of the returned forces (as
      ``solve_exact``), ``mu_star`` and ``margins`` at that s* (Eqs. 15, 24);
    * ``certificate``: ``"zero"`` (s* = 0), ``"kkt"`` (dual wrench y, cone multipliers, upper =
      U(f), lower = L(y), the non-strict Farkas bound) or ``"separating_wrench"`` (infeasible).
      Every row passes the checks of :func:`forcedist.exact.verify_certificate`, re-done here
      vectorised, or the stance is left to ``solve_exact``: the forces balance the load to 1e-9
      of its scale (``ContactProblem.load_scale``), L(y) >= U(f) - 1e-7 at a KKT optimum, and
      L(y) = +inf by the strict Farkas test for a separating wrench;
    * ``components`` (feasible): the nine components of Section 3.2.
    """
    from forcedist.bounds import cone_angles, farkas_limits, opening_demands
    from forcedist.exact_vector import OPTIMAL, UNDECIDED, ZERO, solve_vector
    from forcedist.opening import check_opening, intermediate_mu, margins_from_mu_star
    from forcedist.units import PRIORITY_RATIO_MAX, unit_factors

    opening = check_opening(opening)
    n = len(records)
    out: list[dict | None] = [None] * n
    k = records[0].num_contacts
    if k != 3:
        return out
    a = _stack(records)
    with np.errstate(all="ignore"):
        P_all = a["priorities"]
        ok = (
            a["simple"]  # no max_force, no linear force limits
            & np.all(a["mu"] > 0, axis=-1)
            & np.all(P_all > 0, axis=-1)
            & np.all(np.linalg.norm(a["normals"], axis=-1) > 0.5, axis=-1)  # unit normals
            & (np.max(P_all, axis=-1) <= PRIORITY_RATIO_MAX * np.min(P_all, axis=-1))
            & (np.any(a["force"] != 0, axis=-1) | np.any(a["moment"] != 0, axis=-1))
        )
        ok &= _plane_margin_ok(a["positions"])
    idx = np.nonzero(ok)[0]
    if idx.size:
        # loads or priorities far from O(1) (solve_exact rescales them by powers of two): the
        # single-line path
        load_f, prio_f = unit_factors(
            a["positions"][idx], a["force"][idx], a["moment"][idx], P_all[idx]
        )
        idx = idx[(load_f == 1.0) & (prio_f == 1.0)]
    if idx.size == 0:
        return out
    pos, nrm, mu, P = (a[key][idx] for key in ("positions", "normals", "mu", "priorities"))
    nrm = nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)
    force, moment = a["force"][idx], a["moment"][idx]
    with np.errstate(all="ignore"):
        vs = solve_vector(pos, nrm, mu, P, force, moment, opening)
    feasible_v = (vs.status == OPTIMAL) | (vs.status == ZERO)
    fast = vs.status != UNDECIDED
    is_zero = vs.status == ZERO
    wrench = np.concatenate([force, moment], axis=-1)
    with np.errstate(all="ignore"):
        F = np.where(feasible_v[:, None, None], vs.forces, 0.0)
        upper = np.max(opening_demands(cone_angles(nrm, F), mu, P, opening), axis=-1)
        upper = np.where(is_zero, 0.0, upper)
        y = np.where(np.isfinite(vs.dual_wrench), vs.dual_wrench, 0.0)
        lower = farkas_limits(y, pos, nrm, mu, P, opening)
        separated = (np.sum(y * wrench, axis=-1) > 0) & (lower == np.inf)
        mu_star = intermediate_mu(mu, P, np.where(feasible_v, upper, 0.0), opening)
        margins = margins_from_mu_star(mu, mu_star)
        # each row must pass its own certificate check (forcedist.exact.verify_certificate):
        # forces balance the load to 1e-9 of its scale, and at a KKT optimum L(y) >= U(f) - 1e-7
        residual = np.concatenate(
            [F.sum(axis=1) + force, np.cross(pos, F).sum(axis=1) + moment], axis=-1
        )
        spread = np.max(np.linalg.norm(pos - pos.mean(axis=1, keepdims=True), axis=-1), axis=-1)
        load = np.linalg.norm(force, axis=-1) + np.linalg.norm(moment, axis=-1) / np.maximum(
            spread, 1e-12
        )
        balanced = np.max(np.abs(residual), axis=-1) <= 1e-9 * load
        kkt_ok = is_zero | (lower >= upper - 1e-7)
    fast &= np.where(feasible_v, np.isfinite(upper) & balanced & kkt_ok, separated)
    # the JSON rows: Python lists made once per array (tolist), only of the rows that need them
    rows = idx.tolist()
    infeasible = np.nonzero(fast & ~feasible_v)[0]
    zeros = [0.0] * k
    for m, mu_m, y_m in zip(
        infeasible.tolist(),
        mu[infeasible].tolist(),
        vs.dual_wrench[infeasible].tolist(),
        strict=True,
    ):
        out[rows[m]] = {
            "feasible": False,
            "forces": None,
            "margins": None,
            "mu_star": mu_m,
            "method": "exact",
            "opening": opening,
            "opening_scale": None,
            "bounded": True,
            "solver": "newton",
            "certificate": {
                "kind": "separating_wrench",
                "dual_wrench": y_m,
                "cap_multipliers": zeros,
                "verified": True,
            },
            "certified": True,  # as solve_exact: the wrench was re-checked above
        }
    feasible = np.nonzero(fast & feasible_v)[0]
    zero = is_zero[feasible].tolist()
    columns = zip(
        feasible.tolist(),
        zero,
        F[feasible].tolist(),
        margins[feasible].tolist(),
        mu_star[feasible].tolist(),
        upper[feasible].tolist(),
        lower[feasible].tolist(),
        vs.dual_wrench[feasible].tolist(),
        vs.cone_multipliers[feasible].tolist(),
        _components(pos[feasible], F[feasible]).tolist(),
        strict=True,
    )
    for m, is_zero, F_m, margins_m, mu_star_m, upper_m, lower_m, y_m, lam_m, comps_m in columns:
        if is_zero:
            certificate = {"kind": "zero", "upper": 0.0, "lower": 0.0}
        else:
            certificate = {
                "kind": "kkt",
                "dual_wrench": y_m,
                "cone_multipliers": lam_m,
                "upper": upper_m,
                "lower": lower_m,
            }
        out[rows[m]] = {
            "feasible": True,
            "forces": F_m,
            "margins": margins_m,
            "mu_star": mu_star_m,
            "method": "exact",
            "opening": opening,
            "opening_scale": upper_m,
            "bounded": True,
            "solver": "zero" if is_zero else "newton",
            "certificate": certificate,
            "components": dict(zip(_COMPONENTS, comps_m, strict=True)),
            "certified": True,  # as solve_exact: the certificate was checked above
        }
    return out
