"""Linear analysis of the co-simulated FMUs as they run: the connected FMUs of a system file
(ours, or a user's controller FMU in the controller's place) identified through FMI alone as
the sampled-data system the master steps, at its communication step and coupling order.

What is identified, and how:

* the system: the FMUs of a folder (`<Model>.fmu` for every model the system file names, the
  master's rule; the FMU inside may carry its own model identifier), wired and ordered by the
  system file, initialised and stepped as `master.CoSimulation` does (Gauss-Seidel: each unit
  sees the outputs its predecessors produced in the same step; Jacobi: every unit sees the
  outputs of the step before). `FmuSystem` does this with the master's own units
  (`master.FMUUnit`); a test holds its unperturbed run against the master's bit for bit.
* operating points: the trimmed glide (the plant starts trimmed, the controller holds r_cmd = 0
  or psi_cmd = psi_p) and a steady turn (r_cmd = the yaw rate the plant settles to with the
  brake held at `turn_delta_a` in the controller's open-loop mode), each flown for a settling
  time and then saved with every FMU's state (fmi2GetFMUstate) and the master's last outputs.
* experiments (`Channel`): from the snapshot, one command input perturbed by a one-step pulse
  of +a, -a, +a/2 and -a/2, and an unperturbed run, N steps each, the snapshot restored before
  each. (y(+a) - y(-a)) / 2a are the Markov parameters of the loop (even-order terms, such as
  the brake's |delta_a| terms at the symmetric glide, cancel, as the model-level analysis's
  central differences do). Differencing against the unperturbed run from the same snapshot
  gives heading-relative responses in a turn, where the heading is not at rest. The checks
  reported per channel: the two amplitudes' Markov parameters against each other (what is not
  linear, plus round-off), the even part against the odd one (the asymmetry), and the
  unperturbed run repeated from the snapshot (that save and restore reproduce the run).
* the loop broken at the heading error: the controller's psi_cmd is set, every step, to the
  heading the controller is fed that step plus the perturbation e_psi, so the law sees
  psi_cmd - psi_p = e_psi while psi_p enters it everywhere else as it does in the closed loop
  (the model-level analysis's 'heading_error' mode).
* the discrete model: the eigensystem realization algorithm (`era`) on the Markov parameters,
  its order the number of Hankel singular values above the distortion the amplitude check
  measured; python-control state-space systems with dt = h, analysed with linear.py's own
  figures (`dt_bandwidth`, `dt_margins`, `modal_weights`).

An FMU that cannot save and restore its state (canGetAndSetFMUstate false in its
modelDescription) cannot be run from a snapshot: the channels are then identified from step
responses in one long run (`method="steps"`): at the operating point the command steps to +a,
back, to -a and back, each held N steps; each step's response is taken against the trend of
the outputs before it (a straight line fitted to the last steps, so that a ramping heading is a
trend, not a response), and the four combined with signs that cancel the even part and a
constant drift. It assumes the loop has settled before each step and the trend is straight;
the README gives its accuracy on our FMUs.

What I/O identification cannot give: modes that the perturbed commands do not excite, or that
no recorded output shows (in the symmetric glide the longitudinal modes do not respond to a
lateral command; the structural neutral modes, position and heading, are not modes of the
heading-relative outputs), and modes whose share of the response is below the distortion the
amplitude check measures. The zero dynamics reported are the identified modes of the inner
loop seen in the plant's heading-invariant outputs, other than the loop's own poles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..models.errors import ModelInputError

PLANT_MODELS = ("Parafoil9DOF",)
CONTROLLER_MODEL = "NDIController"
# heading-invariant outputs of the plant that show the zero dynamics (those it has are recorded)
MODE_OUTPUTS = ("phi_p", "theta_p", "phi_b", "theta_b", "p_p", "q_p", "r_p", "p_b", "q_b", "r_b",
                "alpha_p", "beta_p", "V_a", "gamma")
NEUTRAL_Z = 1e-3          # |z - 1| / h [1/s] below which an identified mode is neutral
MODE_CONSISTENCY = 3      # outputs that must show a mode for it to count as identified
ERA_ROWS = 200           # block rows of ERA's Hankel matrix at most (the largest order it can fit)
ERA_MODE_FLOOR = 1e-7     # relative Hankel singular value below which a mode is not fitted


class FmuLinearError(ModelInputError):
    """The FMUs, the system or the settings cannot be analysed as given."""


# ----- the eigensystem realization algorithm -----------------------------------------------

def era(markov, dt: float, order: int | None = None, rel_tol: float = 1e-9, rows: int | None = None):
    """A discrete state-space realization of Markov parameters by the eigensystem realization
    algorithm (ERA): the block Hankel matrices H0 = [Y_(i+j+1)]
    and H1 = [Y_(i+j+2)], the SVD H0 = U S V^T truncated to n, A = S^-1/2 U^T H1 V S^-1/2,
    B = the first m columns of S^1/2 V^T, C = the first p rows of U S^1/2, D = 0.

    markov: (N, p, m) array, markov[k] the outputs k+1 steps after a unit pulse at step 0 (Y_1 ...
    Y_N; the direct term Y_0 is zero for a sampled loop whose command acts over the next step).
    order: the model order; None: the number of singular values above rel_tol times the largest.
    rows: block rows of the Hankel matrix (default half the parameters, at most ERA_ROWS: the
    order it can give; the columns take the rest of the record). Returns
    (control.StateSpace with dt, singular values)."""
    import control
    Y = np.asarray(markov, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None, None]
    N, p, m = Y.shape
    r = min(N // 2, ERA_ROWS) if rows is None else int(rows)
    s = N - r
    if r < 1 or s < 1:
        raise FmuLinearError(f"ERA needs at least 2 Markov parameters; got {N}")
    idx = np.arange(r)[:, None] + np.arange(s)[None, :]
    Yz = np.concatenate([Y, np.zeros((1, p, m))])             # Y_(N+1) = 0: H1's last corner
    H0 = Y[idx].transpose(0, 2, 1, 3).reshape(r * p, s * m)
    H1 = Yz[idx + 1].transpose(0, 2, 1, 3).reshape(r * p, s * m)
    U, S, Vt = np.linalg.svd(H0, full_matrices=False)
    if S[0] == 0.0:
        raise FmuLinearError("ERA: the Markov parameters are all zero (the output does not respond)")
    n = int(np.sum(S > rel_tol * S[0])) if order is None else int(order)
    n = max(1, min(n, len(S) - 1))
    sq = np.sqrt(S[:n])
    A = (U[:, :n].T @ H1 @ Vt[:n].T) / np.outer(sq, sq)
    B = (sq[:, None] * Vt[:n])[:, :m]
    C = (U[:, :n] * sq)[:p]
    return control.ss(A, B, C, np.zeros((p, m)), dt=dt), S


# ----- the connected FMUs, stepped as the master steps them ---------------------------------

@dataclass
class Snapshot:
    """Every unit's FMU state, the outputs the master last read and the step counter."""

    states: dict
    latest: list
    k: int


class FmuSystem:
    """The FMUs of a system file from a folder, connected, initialised and stepped with the
    system's coupling, with command inputs the master leaves to the caller.

    commands: {instance: [input names]} set by the caller every step (inputs no connection
    feeds); record: ["instance.output", ...] returned every step. The units are the master's
    (`master.FMUUnit`), bound to their connected inputs plus the commands and to their
    connected outputs plus the recorded ones.

    It starts and steps the units as `master.CoSimulation` does (the same order, start values,
    initial links and coupling; a test holds its unperturbed flight equal to the master's bit
    for bit) but from the FMUs' own model descriptions: the master binds every output the
    project's component declares, which a user's FMU in a unit's place need not have."""

    def __init__(self, fmu_dir, system, h: float, *, parameters: dict | None = None,
                 commands: dict | None = None, record=(), t0: float = 0.0):
        from .master import _fmu_info
        self.system, self.h, self.t0 = system, float(h), float(t0)
        self.parameters = {i: dict(v) for i, v in (parameters or {}).items()}
        self.commands = {i: list(v) for i, v in (commands or {}).items()}
        self.record = list(record)
        d = Path(fmu_dir)
        if not d.is_dir():
            raise FmuLinearError(f"--fmus {str(d)!r}: not a folder; expected the folder holding the system's FMUs "
                                 f"({', '.join(sorted(f'{m}.fmu' for m in set(system.components.values())))})")
        present = sorted(p.name for p in d.glob("*.fmu"))
        self.paths, self.md, self.digest = {}, {}, {}
        for model in sorted(set(system.components.values())):
            p = d / f"{model}.fmu"
            if not p.is_file():
                insts = [i for i, m in system.components.items() if m == model]
                raise FmuLinearError(
                    f"--fmus {str(d)!r}: no {p.name} (the FMU of {', '.join(insts)} in system {system.name!r}); "
                    f"FMUs there: {', '.join(present) if present else 'none'}")
            try:
                md, digest = _fmu_info(p)
            except ModelInputError as exc:
                raise FmuLinearError(str(exc)) from None
            if md.coSimulation is None:
                raise FmuLinearError(f"{p}: not a co-simulation FMU (the analysis steps FMI 2.0 co-simulation FMUs)")
            if not str(md.fmiVersion).startswith("2."):
                raise FmuLinearError(f"{p}: FMI version {md.fmiVersion}; expected 2.0")
            self.paths[model], self.md[model], self.digest[model] = p, md, digest
        self.vars = {inst: {v.name: v for v in self.md[m].modelVariables} for inst, m in system.components.items()}
        self._check_interface()
        self.units = {}
        self.latest: list = []
        self.k = 0

    # -- the interface the analysis needs
    def _need(self, inst: str, name: str, causalities, why: str):
        v = self.vars[inst].get(name)
        model = self.system.components[inst]
        if v is None:
            raise FmuLinearError(f"{self.paths[model]} ({inst}): no variable {name!r}; expected {why}")
        if v.causality not in causalities:
            raise FmuLinearError(f"{self.paths[model]} ({inst}): variable {name!r} is {v.causality}; expected "
                                 f"{' or '.join(causalities)} ({why})")
        if v.type != "Real":
            raise FmuLinearError(f"{self.paths[model]} ({inst}): variable {name!r} is {v.type}; expected Real ({why})")

    def _check_interface(self):
        s = self.system
        for src, dst in s.connections:
            for ref, caus, what in ((src, ("output",), "the source of connection"),
                                    (dst, ("input",), "the destination of connection")):
                inst, name = ref.split(".", 1)
                self._need(inst, name, caus, f"{what} {src} -> {dst} of system {s.name!r}")
        for src, dst in s.initial_links:
            for ref, caus in ((src, ("parameter",)), (dst, ("input",))):
                inst, name = ref.split(".", 1)
                if name not in self.vars[inst]:
                    raise FmuLinearError(f"{self.paths[s.components[inst]]} ({inst}): no variable {name!r}; expected "
                                         f"by the initial link {src} -> {dst} of system {s.name!r}")
        fed = s.fed
        for inst, names in self.commands.items():
            for n in names:
                if f"{inst}.{n}" in fed:
                    raise FmuLinearError(f"system {s.name!r}: {inst}.{n} is fed by {fed[f'{inst}.{n}']}; the analysis "
                                         f"sets that command itself (remove the connection)")
                self._need(inst, n, ("input",), f"the command input {n} the analysis perturbs")
        for ref in self.record:
            inst, n = ref.split(".", 1)
            self._need(inst, n, ("output",), "an output the analysis records")
        for inst, values in self.parameters.items():
            for n in values:
                if n not in self.vars[inst]:
                    raise FmuLinearError(f"{self.paths[s.components[inst]]} ({inst}): no variable {n!r} to set")

    def can_snapshot(self) -> dict:
        """{instance: whether its FMU declares canGetAndSetFMUstate}."""
        return {inst: bool(self.md[m].coSimulation.canGetAndSetFMUstate) for inst, m in self.system.components.items()}

    # -- lifecycle, as master.CoSimulation.instantiate / initialize
    def start(self, starts: dict | None = None):
        """Instantiate and initialise every unit in the system's order (parameters, then inputs fed
        by units already initialised, or by initial links); `starts`: {instance: {name: value}}
        applied after the parameters (the commands' start values)."""
        from .master import CoSimError, FMUUnit
        s = self.system
        self.terminate()
        self.units = {}
        try:
            for inst in s.order:
                model = s.components[inst]
                u = FMUUnit(inst, self.md[model].coSimulation.modelIdentifier, self.paths[model], self.md[model],
                            self.digest[model])
                self.units[inst] = u
                u.instantiate()
            fed = s.fed
            outs = {inst: [] for inst in s.order}
            for src, _dst in s.connections:
                i, n = src.split(".", 1)
                if n not in outs[i]:
                    outs[i].append(n)
            for ref in self.record:
                i, n = ref.split(".", 1)
                if n not in outs[i]:
                    outs[i].append(n)
            self.columns, pos = [], 0
            self.offsets, self.in_src, self.n_cmd, self.fed_inputs = {}, {}, {}, {}
            for inst in s.order:
                self.columns += [f"{inst}.{n}" for n in outs[inst]]
                self.offsets[inst] = (pos, pos + len(outs[inst]))
                pos += len(outs[inst])
            col = {c: j for j, c in enumerate(self.columns)}
            for inst in s.order:
                ins = [dst.split(".", 1)[1] for src, dst in s.connections if dst.split(".", 1)[0] == inst]
                ins = list(dict.fromkeys(ins))
                self.in_src[inst] = [col[fed[f"{inst}.{n}"]] for n in ins]
                self.fed_inputs[inst] = ins
                cmds = self.commands.get(inst, [])
                self.n_cmd[inst] = len(cmds)
                self.units[inst].bind(ins + cmds, outs[inst])
            self.col = col
            self.rec_idx = [col[r] for r in self.record]
            links = {dst: src for src, dst in s.initial_links}
            latest = [0.0] * len(self.columns)
            done = set()
            for inst in s.order:
                u = self.units[inst]
                for n, v in self.parameters.get(inst, {}).items():
                    u.queue_start(n, v)
                for n, v in (starts or {}).get(inst, {}).items():
                    u.queue_start(n, v)
                for n in [v.name for v in self.md[s.components[inst]].modelVariables if v.causality == "input"]:
                    ref = f"{inst}.{n}"
                    src = fed.get(ref)
                    if src is not None and src.split(".", 1)[0] in done:
                        u.queue_start(n, latest[col[src]])
                    elif ref in links:
                        u.queue_start(n, self._value(links[ref]))
                u.initialize(self.t0, self.t0 + 1e6)
                a, b = self.offsets[inst]
                latest[a:b] = u.get_outputs()
                done.add(inst)
        except CoSimError as exc:
            self.terminate()
            raise FmuLinearError(f"the FMUs could not be started: {exc}") from None
        except Exception as exc:  # noqa: BLE001 - fmpy raises its own FMICallException
            problems = []
            for u in self.units.values():
                problems += u.problems()
            self.terminate()
            raise FmuLinearError(f"the FMUs could not be started: {type(exc).__name__}: {exc}"
                                 + (f" -- FMU log: {'; '.join(problems[-5:])}" if problems else "")) from None
        self.latest = latest
        self.k = 0

    def _value(self, ref: str):
        """A parameter's value: as set, else the FMU's start value."""
        inst, n = ref.split(".", 1)
        if n in self.parameters.get(inst, {}):
            return self.parameters[inst][n]
        v = self.vars[inst][n]
        return float(v.start) if v.type == "Real" else v.start

    def terminate(self):
        for u in getattr(self, "units", {}).values():
            try:
                u.terminate()
            except Exception:  # noqa: BLE001 - freeing after a failure
                pass
        self.units = {}

    # -- stepping
    def run(self, n: int, command, fed_index: dict | None = None) -> np.ndarray:
        """n steps; returns the recorded outputs after each step, (n, len(record)).

        command(k, inst, fed) -> the values of inst's commands at step k (k counts from the
        call), given the list of inputs the connections feed it this step (the value fed to
        its input i is fed[i]). Coupling: Gauss-Seidel or Jacobi as the system says."""
        from .master import CoSimError
        s = self.system
        units, latest, h = self.units, self.latest, self.h
        plan = [(inst, units[inst], self.in_src[inst], *self.offsets[inst], self.n_cmd[inst]) for inst in s.order]
        out = np.empty((n, len(self.rec_idx)))
        rec = self.rec_idx
        jacobi = s.coupling == "jacobi"
        k0 = self.k
        inst = s.order[0]

        def feed(k, inst, u, src, nc, values):
            # the unit's connected inputs (from `values`), then its commands, in one set
            vals = [values[i] for i in src]
            if nc:
                vals += command(k, inst, vals)
            if vals:
                u.set_inputs(vals)

        try:
            for k in range(n):
                t = self.t0 + (k0 + k) * h
                if jacobi:
                    snap = list(latest)
                    for inst, u, src, a, b, nc in plan:
                        feed(k, inst, u, src, nc, snap)
                    for inst, u, src, a, b, nc in plan:
                        u.do_step(t, h)
                    for inst, u, src, a, b, nc in plan:
                        latest[a:b] = u.get_outputs()
                else:
                    for inst, u, src, a, b, nc in plan:
                        feed(k, inst, u, src, nc, latest)
                        u.do_step(t, h)
                        latest[a:b] = u.get_outputs()
                out[k] = [latest[i] for i in rec]
        except CoSimError as exc:
            problems = units[inst].problems() if inst in units else []
            raise FmuLinearError(f"{inst} failed at t = {self.t0 + (k0 + k) * h:.6g} s: {exc}"
                                 + (f" -- FMU log: {'; '.join(problems[-5:])}" if problems else "")) from None
        self.k = k0 + n
        return out

    def set_input(self, inst: str, name: str, value):
        self.units[inst].set_input(name, value)

    def snapshot(self) -> Snapshot:
        return Snapshot({i: u.get_state() for i, u in self.units.items()}, list(self.latest), self.k)

    def restore(self, snap: Snapshot):
        for i, u in self.units.items():
            u.set_state(snap.states[i])
        self.latest[:] = snap.latest
        self.k = snap.k

    def free(self, snap: Snapshot):
        for i, u in self.units.items():
            if u.live:
                u.fmu.freeFMUState(snap.states[i])
        snap.states = {}


# ----- experiments ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Channel:
    """One loop to identify: the controller's command input perturbed (the others held at their
    operating values), the controller's mode, and the plant's output of the loop.

    relative_to: the controller input whose fed value is added to the command every step (the
    loop broken at the heading error: psi_cmd = psi_p fed + e_psi)."""

    name: str
    command: str
    mode: int | None
    output: str
    relative_to: str | None = None
    outputs: tuple = ()              # further recorded outputs identified with the loop's (modes)


@dataclass
class Experiments:
    """The runs of one channel and what they show."""

    channel: Channel
    amplitude: float
    markov: np.ndarray               # (N, p): Markov parameters of the channel's outputs
    outputs: tuple
    distortion: float                # |M(a) - M(a/2)| / |M(a)| of the loop's output
    asymmetry: float                 # |y(+a) + y(-a) - 2 y0| / |y(+a) - y(-a)|
    repeat: float                    # max |difference| of the unperturbed run repeated from the snapshot
    method: str = "snapshot"
    runs: int = 0
    notes: list = field(default_factory=list)


class Identifier:
    """Operating points and experiments on an `FmuSystem` with a controller instance `ctrl`
    whose command inputs are `commands` (r_cmd and/or psi_cmd) and a plant instance `plant`."""

    def __init__(self, fs: FmuSystem, ctrl: str, plant: str, commands: list, has_mode: bool, n_steps: int):
        self.fs, self.ctrl, self.plant = fs, ctrl, plant
        self.commands = list(commands)
        self.has_mode = has_mode
        self.n = int(n_steps)
        self.values = {c: 0.0 for c in self.commands}    # the commands' operating values
        self.mode = None
        self.runs = 0

    def rec(self, name: str) -> int:
        return self.fs.record.index(f"{self.plant}.{name}")

    def restore(self, snap: Snapshot):
        self.fs.restore(snap)
        self.mode = None                 # the snapshot holds the mode input it was taken with

    def set_mode(self, mode):
        if self.has_mode and mode is not None and mode != self.mode:
            self.fs.set_input(self.ctrl, "mode", int(mode))
            self.mode = mode

    def fly(self, n: int, channel: Channel | None = None, signal=None) -> np.ndarray:
        """n steps at the operating values, with `signal[k]` added to the channel's command."""
        cmds, values = self.commands, self.values
        j = cmds.index(channel.command) if channel is not None else None
        rel = None
        if channel is not None and channel.relative_to is not None:
            rel = self.fs.fed_inputs[self.ctrl].index(channel.relative_to)
        base = [values[c] for c in cmds]

        def command(k, inst, fed):
            v = list(base)
            if j is not None:
                v[j] = (fed[rel] if rel is not None else v[j]) + (signal[k] if signal is not None else 0.0)
            return v

        self.set_mode(channel.mode if channel is not None else None)
        self.runs += 1
        return self.fs.run(n, command)

    def pulse_runs(self, snap: Snapshot, ch: Channel, a: float) -> tuple:
        """(y(+a), y(-a)): the recorded outputs after one-step pulses of +-a, from the snapshot."""
        out = []
        for sgn in (1.0, -1.0):
            self.restore(snap)
            sig = np.zeros(self.n)
            sig[0] = sgn * a
            out.append(self.fly(self.n, ch, sig))
        return tuple(out)

    def identify_snapshot(self, snap: Snapshot, ch: Channel, a: float, target: float = 1e-4,
                          tries: int = 4) -> Experiments:
        """The channel's Markov parameters from pulses of +-a/2, checked against those of +-a
        (a halved while the two disagree by more than `target`, at most `tries` times; their
        difference is the distortion reported: the error of the smaller amplitude's when what is
        not linear grows with the amplitude)."""
        cols = [self.rec(ch.output)] + [self.rec(o) for o in ch.outputs]
        self.restore(snap)
        y0 = self.fly(self.n, ch)
        self.restore(snap)
        y0b = self.fly(self.n, ch)
        repeat = float(np.max(np.abs(y0 - y0b)))
        best = None
        yp, ym = self.pulse_runs(snap, ch, a)
        for _ in range(tries):
            yp2, ym2 = self.pulse_runs(snap, ch, a / 2)
            M1 = (yp - ym)[:, cols] / (2 * a)
            M2 = (yp2 - ym2)[:, cols] / a
            dist = float(np.linalg.norm(M1[:, 0] - M2[:, 0]) / max(np.linalg.norm(M1[:, 0]), 1e-300))
            asym = float(np.linalg.norm((yp2 + ym2 - 2 * y0)[:, cols[0]])
                         / max(np.linalg.norm((yp2 - ym2)[:, cols[0]]), 1e-300))
            if best is None or dist < best[0]:
                best = (dist, a / 2, M2, asym)
            if dist <= target:
                break
            a, yp, ym = a / 2, yp2, ym2
        dist, a, M, asym = best
        return Experiments(ch, a, M, (ch.output,) + tuple(ch.outputs), dist, asym, repeat, runs=self.runs)

    # -- the fallback: step responses in one run
    def identify_steps(self, ch: Channel, a: float, trend: int = 50) -> Experiments:
        """The channel's Markov parameters from one run at the operating point: the command
        steps to +a, back to its value, to -a and back, each held N steps. Each step's response
        is taken against the straight line fitted to the `trend` samples before it and the four
        combined with signs that cancel the even part; their two halves against each other are
        the distortion reported."""
        n = self.n
        cols = [self.rec(ch.output)] + [self.rec(o) for o in ch.outputs]
        pre = self.fly(trend, ch)
        sig = np.concatenate([np.full(n, a), np.zeros(n), np.full(n, -a), np.zeros(n)])
        y = np.vstack([pre, self.fly(4 * n, ch, sig)])[:, cols]
        kk = np.arange(n)
        resp = []
        for j in range(4):
            k0 = trend + j * n
            base = y[k0 - trend:k0]
            x = np.arange(-trend, 0)
            slope = np.polyfit(x, base, 1)                     # (2, p): the trend of each output
            line = slope[0][None, :] * kk[:, None] + slope[1][None, :]
            resp.append(y[k0:k0 + n] - line)
        s_up = (resp[0] - resp[2]) / (2 * a)                 # from rest: +a, -a
        s_back = (resp[3] - resp[1]) / (2 * a)               # back to rest: from -a, from +a
        step = 0.5 * (s_up + s_back)
        M = np.diff(np.vstack([np.zeros((1, step.shape[1])), step]), axis=0)
        dist = float(np.linalg.norm(np.diff(s_up[:, 0] - s_back[:, 0], prepend=0.0))
                     / max(np.linalg.norm(M[:, 0]), 1e-300))
        asym = float(np.linalg.norm(resp[0][:, 0] + resp[2][:, 0]) / max(np.linalg.norm(resp[0][:, 0] - resp[2][:, 0]),
                                                                        1e-300))
        return Experiments(ch, a, M, (ch.output,) + tuple(ch.outputs), dist, asym, math.nan, method="steps",
                           runs=self.runs)


# ----- the analysis ----------------------------------------------------------------------------

@dataclass(frozen=True)
class FmuLinearConfig:
    """What to analyse: the FMU folder and the system (a built-in name or a file), the
    communication step h [s], the method ("auto": snapshots where every FMU can save and restore
    its state, else step responses; "snapshot"; "steps"), the design the loops are checked
    against (omega_r, omega_psi [rad/s], tolerance), the experiments' length (n_steps) and
    amplitude (of r_cmd [rad/s] and psi_cmd [rad]), the settling times [s], the steady turn
    (turn_rate [rad/s]; None: the yaw rate the plant settles to with the brake held at
    turn_delta_a in the controller's open-loop mode 0) and further start values
    {instance: {name: value}}."""

    fmu_dir: object = None
    system: object = "default"
    h: float = 0.01
    method: str = "auto"
    omega_r: float = 5.0
    omega_psi: float = 2.0
    tolerance: float = 0.10
    n_steps: int = 1000
    amplitude: float = 1e-4
    settle: float = 20.0
    turn_settle: float = 30.0
    turn_delta_a: float = 0.05
    turn_rate: float | None = None
    parameters: dict = field(default_factory=dict)


METHODS = ("auto", "snapshot", "steps")


def _instances(system, models) -> list:
    return [i for i in system.order if system.components[i] in models]


def _reaches(system, a: str, b: str) -> bool:
    """Whether outputs of instance a feed instance b, directly or through other units."""
    edges = {}
    for src, dst in system.connections:
        edges.setdefault(src.split(".", 1)[0], set()).add(dst.split(".", 1)[0])
    seen, todo = set(), [a]
    while todo:
        i = todo.pop()
        for j in edges.get(i, ()):
            if j == b:
                return True
            if j not in seen:
                seen.add(j)
                todo.append(j)
    return False


def _siso(exp: Experiments, h: float):
    """ERA of the loop's own output, its order from the distortion measured; the modes whose
    residue is below ten times that distortion (of the largest) dropped: below it the data do not
    tell a mode from the fit's own (`linear._drop_negligible_modes`)."""
    from .linear import _drop_negligible_modes
    G, S = era(exp.markov[:, 0], h, rel_tol=max(exp.distortion, 1e-9))
    return _drop_negligible_modes(G, rel=max(10.0 * exp.distortion, 1e-9)), S


def _loop_figures(G, h: float) -> dict:
    from .linear import dcgain, dominant_poles, is_stable, sampled_poles
    poles = sampled_poles(G)
    stable = is_stable(G)
    by_rate = sorted(poles, key=lambda q: -q[0].real)
    return {"poles": [[p.real, p.imag] for p, _ in by_rate], "pole_weights": [w for _, w in by_rate],
            "dominant_poles": [[p.real, p.imag] for p in dominant_poles(poles)],
            "dc_gain": dcgain(G) if stable else math.nan, "order": int(G.nstates), "stable": stable}


def _exp_doc(e: Experiments, order: int) -> dict:
    return {"channel": e.channel.name, "command": e.channel.command, "mode": e.channel.mode,
            "output": e.channel.output, "method": e.method, "amplitude": e.amplitude, "steps": int(e.markov.shape[0]),
            "distortion": e.distortion, "asymmetry": e.asymmetry, "repeat_difference": e.repeat, "era_order": order}


class FmuAnalysis:
    """The identification and the loops' figures of one system of FMUs (`FmuLinearConfig`)."""

    def __init__(self, config: FmuLinearConfig):
        from .runspec import RunSpecError, load_system
        self.config = cfg = config
        if cfg.method not in METHODS:
            raise FmuLinearError(f"method {cfg.method!r}; expected one of {', '.join(METHODS)}")
        if not (cfg.h > 0.0 and math.isfinite(cfg.h)):
            raise FmuLinearError(f"h = {cfg.h!r} s; expected a positive communication step")
        if cfg.fmu_dir is None:
            raise FmuLinearError("no FMU folder given (--fmus DIR)")
        try:
            self.system = system = load_system(cfg.system)
        except RunSpecError as exc:
            raise FmuLinearError(f"system {cfg.system!s}: {exc}") from None
        ctrls = _instances(system, (CONTROLLER_MODEL,))
        plants = _instances(system, PLANT_MODELS)
        if len(ctrls) != 1 or len(plants) != 1:
            raise FmuLinearError(
                f"system {system.name!r} has {len(ctrls)} {CONTROLLER_MODEL} and {len(plants)} "
                f"{'/'.join(PLANT_MODELS)} instances; expected one of each (the controller in the loop and the plant)")
        self.ctrl, self.plant = ctrl, plant = ctrls[0], plants[0]
        if not (_reaches(system, ctrl, plant) and _reaches(system, plant, ctrl)):
            raise FmuLinearError(f"system {system.name!r} does not close the loop: expected the controller {ctrl!r} to "
                                 f"feed the plant {plant!r} and the plant to feed the controller (connections: "
                                 f"{', '.join(f'{a} -> {b}' for a, b in system.connections) or 'none'})")
        # the controller's interface, read from its FMU before anything is instantiated
        probe = FmuSystem(cfg.fmu_dir, system, cfg.h, parameters=cfg.parameters)
        cvars = probe.vars[ctrl]
        self.commands = [c for c in ("r_cmd", "psi_cmd") if c in cvars and cvars[c].causality == "input"]
        if not self.commands:
            raise FmuLinearError(f"{probe.paths[system.components[ctrl]]} ({ctrl}): no input r_cmd or psi_cmd; "
                                 f"expected the yaw-rate command r_cmd and/or the heading command psi_cmd")
        self.has_mode = "mode" in cvars and cvars["mode"].causality == "input"
        self.open_loop = self.has_mode and "delta_a_open" in cvars and cvars["delta_a_open"].causality == "input"
        if "psi_cmd" in self.commands and f"{ctrl}.psi_p" not in system.fed:
            raise FmuLinearError(f"system {system.name!r}: {ctrl}.psi_p is fed by no connection; the heading loop "
                                 f"(psi_cmd) needs the controller to be fed the plant's heading psi_p")
        self.snapshot_support = probe.can_snapshot()
        no_state = [f"{i} ({probe.paths[system.components[i]].name})" for i, ok in self.snapshot_support.items()
                    if not ok]
        self.no_state = no_state
        if cfg.method == "snapshot" and no_state:
            raise FmuLinearError(f"method snapshot: {', '.join(no_state)} cannot save and restore its state "
                                 f"(canGetAndSetFMUstate false in its modelDescription); use the step method")
        self.method = cfg.method if cfg.method != "auto" else ("steps" if no_state else "snapshot")
        pvars = probe.vars[plant]
        self.mode_outputs = tuple(o for o in MODE_OUTPUTS if o in pvars and pvars[o].causality == "output"
                                  and o != "r_p")
        record = [f"{plant}.psi_p", f"{plant}.r_p"] + [f"{plant}.{o}" for o in self.mode_outputs]
        self.rho_src = system.fed.get(f"{plant}.rho")
        self.da_src = system.fed.get(f"{plant}.delta_a")
        record += [r for r in (self.rho_src, self.da_src) if r and r not in record]
        self.fs = FmuSystem(cfg.fmu_dir, system, cfg.h, parameters=cfg.parameters,
                            commands={ctrl: self.commands}, record=record)
        self.psi0 = float(self.fs._value(f"{plant}.psi0")) if "psi0" in pvars else 0.0
        self.notes = []
        if no_state:
            self.notes.append(f"{', '.join(no_state)} cannot save and restore its state (canGetAndSetFMUstate "
                              f"false): the loops are identified from step responses in one run (coarser)")
        self.experiments = {}
        self.models = {}
        self.ops = {}
        self._identify()

    # -- operating points and experiments
    def _op_doc(self, y_last, t) -> dict:
        fs, p = self.fs, self.plant
        get = {r: y_last[fs.record.index(r)] for r in fs.record}
        d = {"time": t, "r_p_deg_s": math.degrees(get[f"{p}.r_p"])}
        if self.rho_src:
            d["rho"] = get[self.rho_src]
        if self.da_src:
            d["delta_a"] = get[self.da_src]
        for n, key in (("V_a", "airspeed"), ("alpha_p", "alpha_p_deg"), ("gamma", "gamma_deg")):
            if f"{p}.{n}" in get:
                d[key] = math.degrees(get[f"{p}.{n}"]) if key.endswith("_deg") else get[f"{p}.{n}"]
        return d

    def _identify(self):
        cfg, fs = self.config, self.fs
        h = cfg.h
        n_settle = max(1, int(round(cfg.settle / h)))
        idf = Identifier(fs, self.ctrl, self.plant, self.commands, self.has_mode, cfg.n_steps)
        self.identifier = idf
        idf.values.update({"r_cmd": 0.0, "psi_cmd": self.psi0})
        mode0 = 1 if "r_cmd" in self.commands else 2
        starts = {self.ctrl: {c: idf.values[c] for c in self.commands}}
        if self.has_mode:
            starts[self.ctrl]["mode"] = mode0
        fs.start(starts)
        try:
            idf.mode = mode0 if self.has_mode else None
            y = idf.fly(n_settle)
            self.ops["glide"] = self._op_doc(y[-1], fs.k * h)
            chans = []
            if "r_cmd" in self.commands:
                chans.append(Channel("inner", "r_cmd", 1 if self.has_mode else None, "r_p", outputs=self.mode_outputs))
            if "psi_cmd" in self.commands:
                m2 = 2 if self.has_mode else None
                chans += [Channel("outer_open", "psi_cmd", m2, "psi_p", relative_to="psi_p"),
                          Channel("outer_closed", "psi_cmd", m2, "psi_p")]
            snap = fs.snapshot() if self.method == "snapshot" else None
            for ch in chans:
                if snap is not None:
                    e = idf.identify_snapshot(snap, ch, cfg.amplitude)
                else:
                    idf.set_mode(ch.mode)
                    idf.fly(n_settle // 4, ch)               # the mode switch settles
                    e = idf.identify_steps(ch, cfg.amplitude)
                self.experiments[ch.name] = e
            # the steady turn (yaw-rate loop only)
            self.turn_error = None
            if "r_cmd" not in self.commands:
                self.turn_error = "the controller has no yaw-rate command r_cmd"
            elif cfg.turn_rate is None and not self.open_loop:
                self.turn_error = ("the controller has no open-loop mode (inputs mode and delta_a_open) to find the "
                                   "turn's yaw rate: give it (--turn-rate)")
            else:
                if snap is not None:
                    idf.restore(snap)
                r_turn = cfg.turn_rate
                if r_turn is None:
                    idf.set_mode(0)
                    fs.set_input(self.ctrl, "delta_a_open", float(cfg.turn_delta_a))
                    y = idf.fly(max(1, int(round(cfg.turn_settle / h))))
                    r_turn = float(y[-1, idf.rec("r_p")])
                idf.values["r_cmd"] = r_turn
                ch = Channel("inner_turn", "r_cmd", 1 if self.has_mode else None, "r_p", outputs=self.mode_outputs)
                idf.set_mode(ch.mode)
                y = idf.fly(n_settle, ch)
                self.ops["turn"] = dict(self._op_doc(y[-1], fs.k * h), r_cmd_deg_s=math.degrees(r_turn),
                                        delta_a_open=None if cfg.turn_rate is not None else cfg.turn_delta_a)
                if snap is not None:
                    fs.free(snap)
                    snap = fs.snapshot()
                    self.experiments[ch.name] = idf.identify_snapshot(snap, ch, cfg.amplitude)
                else:
                    self.experiments[ch.name] = idf.identify_steps(ch, cfg.amplitude)
            if snap is not None:
                fs.free(snap)
            self.runs = idf.runs
        finally:
            fs.terminate()
        for name, e in self.experiments.items():
            self.models[name] = _siso(e, h)[0]

    # -- figures
    def design(self) -> dict:
        from .linear import ideal_loops
        return ideal_loops(self.config.omega_r, self.config.omega_psi)

    def inner_report(self, which: str = "inner") -> dict:
        from .linear import dt_bandwidth
        ideal = self.design()
        if which not in self.models:
            why = self.turn_error if which == "inner_turn" and "r_cmd" in self.commands else \
                "the controller has no yaw-rate command r_cmd"
            return {"design": ideal["inner_bandwidth"], "error": why, "ok": None}
        G = self.models[which]
        f = _loop_figures(G, self.config.h)
        bw = dt_bandwidth(G) if f["stable"] else math.nan
        err = bw / ideal["inner_bandwidth"] - 1.0
        dom = f["dominant_poles"][0] if f["dominant_poles"] else [math.nan, 0.0]
        return {"design": ideal["inner_bandwidth"], "omega_r": self.config.omega_r, "bandwidth": bw,
                "relative_error": err, "dominant_pole": dom, **f,
                "ok": bool(f["stable"] and abs(err) <= self.config.tolerance)}

    def outer_report(self) -> dict:
        from .linear import dt_bandwidth, dt_margins
        ideal = self.design()
        if "outer_open" not in self.models:
            return {"design": ideal["crossover"], "error": "the controller has no heading command psi_cmd", "ok": None}
        L, T = self.models["outer_open"], self.models["outer_closed"]
        m = dt_margins(L)
        f = _loop_figures(T, self.config.h)
        err = m["crossover"] / ideal["crossover"] - 1.0
        return {"design": ideal["crossover"], "omega_psi": self.config.omega_psi, "crossover": m["crossover"],
                "relative_error": err, "phase_margin_deg": m["phase_margin_deg"],
                "design_phase_margin_deg": ideal["phase_margin_deg"], "open_loop_order": int(L.nstates),
                "design_poles": [[z.real, z.imag] for z in ideal["closed_poles"]],
                "closed_loop_bandwidth": dt_bandwidth(T) if f["stable"] else math.nan,
                "design_closed_loop_bandwidth": ideal["closed_bandwidth"], **f,
                "ok": bool(f["stable"] and math.isfinite(err) and abs(err) <= self.config.tolerance)}

    def zero_dynamics(self, which: str = "inner") -> dict:
        """The modes of the inner loop identified in the plant's heading-invariant outputs, other
        than the loop's own dominant poles (those of r_cmd -> r_p): ERA of each output's pulse
        response, a mode kept when at least `MODE_CONSISTENCY` outputs show it within 2 % (a
        mode of the system is one eigenvalue whatever the output; what one output's fit alone
        shows may be its fit's), modes slower than the record (|s| < 1/(N h)) reported apart:
        the record cannot tell them from neutral ones."""
        if which not in self.experiments:
            return {"modes": [], "stable": None, "max_real": None, "loop_poles": [], "unresolved": [],
                    "error": self.turn_error if which == "inner_turn" else "the controller has no r_cmd input"}
        e = self.experiments[which]
        if e.method != "snapshot":
            return {"modes": [], "stable": None, "max_real": None, "loop_poles": [], "unresolved": [],
                    "error": f"not identified by the step method (its distortion, {e.distortion:.1e}, hides the weak "
                             f"modes, and what the trend does not remove is common to every output)"}
        h = self.config.h
        M = e.markov
        t_rec = M.shape[0] * h
        sc = np.linalg.norm(M, axis=0)
        keep = sc > 1e-9 * np.max(sc)
        clusters = []
        for j in np.nonzero(keep)[0]:
            G, _ = era(M[:, j], h, rel_tol=max(e.distortion, ERA_MODE_FLOOR))
            for z in np.linalg.eigvals(np.asarray(G.A)):
                s = complex(np.log(complex(z))) / h
                if s.imag < 0:
                    continue
                for c in clusters:
                    if abs(c[0][1] - s) <= 0.02 * max(abs(s), 1.0):
                        c.append((j, s))
                        break
                else:
                    clusters.append([(j, s)])
        need = min(MODE_CONSISTENCY, int(np.sum(keep)))
        modes = []
        for c in clusters:
            if len({j for j, _ in c}) >= need:
                m = complex(np.median([s.real for _, s in c]), np.median([s.imag for _, s in c]))
                modes += [m] if abs(m.imag) < 1e-9 else [m, m.conjugate()]
        slow = [z for z in modes if abs(z) < 1.0 / t_rec]
        rest = [z for z in modes if abs(z) >= 1.0 / t_rec]
        from .linear import dominant_poles, sampled_poles
        own = []
        for p in dominant_poles(sampled_poles(self.models[which])):
            if rest:
                k = int(np.argmin([abs(q - p) for q in rest]))
                if abs(rest[k] - p) <= 0.02 * max(abs(p), 1.0):
                    own.append(rest.pop(k))
        rest = sorted(rest, key=lambda z: (-z.real, abs(z.imag)))
        return {"modes": [[z.real, z.imag] for z in rest],
                "stable": bool(all(z.real < 0 for z in rest)) if rest else None,
                "max_real": float(max(z.real for z in rest)) if rest else None,
                "loop_poles": [[z.real, z.imag] for z in own],
                "unresolved": [[z.real, z.imag] for z in slow], "record_s": t_rec,
                "outputs": [o for o, k in zip(e.outputs, keep) if k],
                "silent_outputs": [o for o, k in zip(e.outputs, keep) if not k]}

    def report(self) -> dict:
        cfg = self.config
        inner, turn, outer = self.inner_report("inner"), self.inner_report("inner_turn"), self.outer_report()
        zd, zd_turn = self.zero_dynamics("inner"), self.zero_dynamics("inner_turn")
        from .linear import combine_checks
        doc = {"source": "fmus", "fmu_dir": str(Path(cfg.fmu_dir).resolve()), "system": self.system.name,
               "system_file": self.system.source or None, "coupling": self.system.coupling, "h": cfg.h,
               "method": self.method, "snapshot_support": self.snapshot_support, "notes": list(self.notes),
               "controller": {"instance": self.ctrl, "fmu": str(self.fs.paths[self.system.components[self.ctrl]]),
                              "model_identifier": self.fs.md[self.system.components[self.ctrl]].coSimulation
                              .modelIdentifier, "commands": self.commands},
               "omega_r": cfg.omega_r, "omega_psi": cfg.omega_psi, "tolerance": cfg.tolerance,
               "operating_points": self.ops, "runs": self.runs,
               "experiments": [_exp_doc(e, int(self.models[k].nstates)) for k, e in self.experiments.items()],
               "inner": inner, "inner_turn": turn, "outer": outer,
               "zero_dynamics": zd, "zero_dynamics_turn": zd_turn}
        doc["checks"] = {"inner": inner["ok"], "inner_turn": turn["ok"], "outer": outer["ok"],
                         "zero_dynamics": combine_checks(zd["stable"], zd_turn["stable"])}
        doc["ok"] = not any(v is False for v in doc["checks"].values())
        return doc


def analyse_fmus(config: FmuLinearConfig) -> dict:
    """The FMU-level report (`FmuAnalysis.report`), with the analysis under "_analysis"."""
    a = FmuAnalysis(config)
    doc = a.report()
    doc["_analysis"] = a
    return doc


# ----- report and plots ----------------------------------------------------------------------

def _pc(x) -> str:
    return f"{100 * x:+.1f} %" if x is not None and math.isfinite(x) else "n/a"


def report_text(doc: dict) -> str:
    """The FMU-level report: the figures of linear.report_text for the loops the controller has."""
    from .linear import _fmt_poles
    yes = lambda ok: "PASS" if ok else ("n/a" if ok is None else "FAIL")   # noqa: E731
    tol = 100 * doc["tolerance"]
    c = doc["controller"]
    L = [f"Linear analysis of the co-simulated FMUs, system {doc['system']!r} ({doc['coupling']}, h = {doc['h']:g} s), "
         f"controller {c['instance']} = {Path(c['fmu']).name} (model {c['model_identifier']}), FMUs from {doc['fmu_dir']}",
         f"  identified through FMI from {'snapshots (fmi2GetFMUstate), pulses' if doc['method'] == 'snapshot' else 'step responses in one run'} "
         f"of {', '.join(c['commands'])}; design omega_r = {doc['omega_r']:g}, omega_psi = {doc['omega_psi']:g} rad/s"]
    L += [f"  note: {n}" for n in doc["notes"]]
    g = doc["operating_points"]["glide"]
    op = (f"  operating points: straight glide at t = {g['time']:g} s" + (f", rho {g['rho']:.4f} kg/m3" if "rho" in g else "")
          + (f", alpha_p {g['alpha_p_deg']:.2f} deg, {g['airspeed']:.2f} m/s" if "airspeed" in g else ""))
    t = doc["operating_points"].get("turn")
    if t:
        op += (f"; steady turn r_cmd {t['r_cmd_deg_s']:.3f} deg/s (r_p {t['r_p_deg_s']:.3f} deg/s"
               + (f", delta_a {t['delta_a']:.4f}" if "delta_a" in t else "") + (f", rho {t['rho']:.4f}" if "rho" in t else "")
               + ")")
    L.append(op)
    L += ["", "  experiments (amplitude; distortion: two amplitudes against each other; asymmetry: even part / odd part;"
              " repeat: the unperturbed run again from the snapshot)"]
    for e in doc["experiments"]:
        rep = "" if e["repeat_difference"] is None or not math.isfinite(e["repeat_difference"]) else \
            f", repeat {e['repeat_difference']:.1e}"
        L.append(f"    {e['channel']:13s} {e['command']}{' (heading-error break)' if e['channel'] == 'outer_open' else ''} "
                 f"-> {e['output']}: {e['method']}, amplitude {e['amplitude']:.2g}, {e['steps']} steps, distortion "
                 f"{e['distortion']:.1e}, asymmetry {e['asymmetry']:.1e}{rep}, ERA order {e['era_order']}")
    L.append("")
    for key, label in (("inner", "glide"), ("inner_turn", "steady turn")):
        i = doc[key]
        if i.get("error"):
            L.append(f"  inner loop r_cmd -> r_p ({label}): not analysed: {i['error']}")
            continue
        L += [f"  inner loop r_cmd -> r_p ({label})   [{yes(i['ok'])}]" + ("" if i["stable"] else "  UNSTABLE"),
              f"    -3 dB bandwidth {i['bandwidth']:.3f} rad/s vs design {i['design']:.3f}: {_pc(i['relative_error'])} "
              f"(tolerance {tol:g} %); DC gain {i['dc_gain']:.4f}; order {i['order']}",
              f"    dominant poles {_fmt_poles(i['dominant_poles'])} 1/s (ln z / h); all {_fmt_poles(i['poles'], 8)}"]
    o = doc["outer"]
    if o.get("error"):
        L.append(f"  outer loop: not analysed: {o['error']}")
    else:
        L += [f"  outer loop, broken at the heading error (inner closed)   [{yes(o['ok'])}]",
              f"    gain crossover {o['crossover']:.3f} rad/s vs design {o['design']:.3f}: {_pc(o['relative_error'])}; "
              f"phase margin {o['phase_margin_deg']:.1f} deg (ideal {o['design_phase_margin_deg']:.1f})",
              f"    closed loop psi_cmd -> psi_p: dominant poles {_fmt_poles(o['dominant_poles'])} (ideal "
              f"{_fmt_poles(o['design_poles'])}), -3 dB bandwidth {o['closed_loop_bandwidth']:.3f} rad/s (ideal "
              f"{o['design_closed_loop_bandwidth']:.3f}), DC gain {o['dc_gain']:.4f}"]
    for key, label in (("zero_dynamics", "glide"), ("zero_dynamics_turn", "steady turn")):
        z = doc[key]
        if z.get("error"):
            if key == "zero_dynamics" or doc["zero_dynamics"].get("error") != z["error"]:
                L.append(f"  zero dynamics ({label}): {z['error']}")
            continue
        head = f"  zero dynamics as identified ({label})"
        if not z["modes"]:
            L.append(f"{head}: no mode besides the loop's own poles")
        else:
            L.append(f"{head}   [{yes(z['stable'])}]: {len(z['modes'])} modes, max real part {z['max_real']:.3f} 1/s: "
                     f"{_fmt_poles(z['modes'], 12)}")
        L.append(f"    from the pulse responses of {', '.join(z['outputs'])} (a mode counts when {MODE_CONSISTENCY} "
                 f"outputs show it); silent: {', '.join(z['silent_outputs']) or 'none'}"
                 + (f"; slower than the {z['record_s']:g} s record, not resolved: {_fmt_poles(z['unresolved'])}"
                    if z["unresolved"] else ""))
    L += ["    not identifiable from these experiments: modes the commands do not excite (in the symmetric glide the "
          "longitudinal ones), modes no recorded output shows (the structural neutral modes), modes slower than the "
          "record, and modes whose share of the responses is below the distortion measured", "",
          "  checks: " + ", ".join(f"{k} {yes(v)}" for k, v in doc["checks"].items()),
          f"  exit status {0 if doc['ok'] else 1}: set by these design checks (n/a: the controller has no such loop)"]
    return "\n".join(L)


def plot(analysis: FmuAnalysis, doc: dict, out_dir: Path) -> list:
    """Bode plots of the identified loops against the ideal cascade, and their step responses."""
    import control
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .linear import bode_figure, save_figure
    out_dir = Path(out_dir)
    ideal = analysis.design()
    h = analysis.config.h
    w = np.geomspace(0.01 * analysis.config.omega_r, 20.0 * analysis.config.omega_r, 600)
    m = analysis.models
    files = []
    lab = "identified from the FMUs"
    if "inner" in m:
        systems = [(m["inner"], "-", f"{lab}, glide")] + ([(m["inner_turn"], ":", f"{lab}, turn")] if "inner_turn" in m
                                                          else []) + [(ideal["inner"], "k--", "ideal cascade")]
        files.append(bode_figure(out_dir / "inner_bode.png", "inner loop r_cmd -> r_p (FMUs)", systems, w))
    if "outer_open" in m:
        files.append(bode_figure(out_dir / "outer_open_bode.png", "outer loop broken at the heading error (FMUs)",
                                 [(m["outer_open"], "-", lab), (ideal["L"], "k--", "ideal cascade")], w,
                                 doc["outer"]["crossover"]))
        files.append(bode_figure(out_dir / "outer_closed_bode.png", "outer loop closed, psi_cmd -> psi_p (FMUs)",
                                 [(m["outer_closed"], "-", lab), (ideal["T"], "k--", "ideal cascade")], w))
    loops = [(k, Gi, tmax, y) for k, Gi, tmax, y in (("inner", ideal["inner"], 10.0 / analysis.config.omega_r,
                                                       "r_p / r_cmd"),
                                                      ("outer_closed", ideal["T"], 25.0 / analysis.config.omega_r,
                                                       "psi_p / psi_cmd")) if k in m]
    if loops:
        fig, axes = plt.subplots(1, len(loops), figsize=(6 * len(loops), 4.5), squeeze=False)
        for ax, (k, Gi, tmax, ylab) in zip(axes[0], loops):
            T = np.linspace(0.0, tmax, 1001)
            _, yi = control.step_response(Gi, T=T)
            ax.plot(T, np.asarray(yi).ravel(), "k--", label="ideal cascade")
            n = int(round(tmax / h)) + 1
            _, y = control.step_response(m[k], T=np.arange(n) * h)
            ax.step(np.arange(n) * h, np.asarray(y).ravel(), where="post", lw=0.8, label=f"{lab}, h = {h:g} s")
            ax.set_xlabel("time [s]")
            ax.set_ylabel(ylab)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
            ax.set_title(f"{'inner' if k == 'inner' else 'outer'} loop step")
        files.append(save_figure(fig, out_dir / "steps.png"))
    return files


def cmd_fmu_linear(args) -> int:
    """`parafoil-cosim linear --fmus DIR`: the report, DIR_OUT/linear.json and the plots."""
    from .linear import write_results
    for opt, val in (("--vehicle", args.vehicle), ("--mismatch", args.mismatch)):
        if val is not None:
            raise FmuLinearError(f"{opt} = {val}: not with --fmus (the FMUs carry their own models)")
    if args.h and len(args.h) != 1:
        raise FmuLinearError(f"--h = {' '.join(f'{x:g}' for x in args.h)}: with --fmus give one communication step")
    if args.turn_rate is not None and not (0.0 < abs(args.turn_rate) <= 45.0):
        raise FmuLinearError(f"--turn-rate = {args.turn_rate:g} deg/s: expected a non-zero yaw rate within 45 deg/s")
    if args.delta_a is not None:
        from ..models.dynamics import DELTA_A_MAX
        if not (0.0 < abs(args.delta_a) <= DELTA_A_MAX):
            raise FmuLinearError(f"--delta-a = {args.delta_a:g}: the turn's open-loop delta_a must be non-zero and "
                                 f"within [-{DELTA_A_MAX:g}, {DELTA_A_MAX:g}]")
    cfg = FmuLinearConfig(fmu_dir=args.fmus, system=args.system or "default", h=args.h[0] if args.h else 0.01,
                          method=args.method, omega_r=args.omega_r or 5.0, omega_psi=args.omega_psi or 2.0,
                          turn_delta_a=args.delta_a if args.delta_a is not None else 0.05,
                          turn_rate=math.radians(args.turn_rate) if args.turn_rate is not None else None)
    doc = analyse_fmus(cfg)
    return write_results(doc, args, report_text, lambda out: plot(doc["_analysis"], doc, out))
