"""The slave behaviour shared by every Python FMU: one table-driven base over a model spec.

``class GearTransmission(Slave, Fmi2Slave)`` with ``spec = GEAR`` and ``binding = FMI2`` is a
whole FMU: :class:`Slave` keeps the values by value reference, checks them against the table,
starts the model when initialisation ends, steps it, serves the typed getters and setters of
both FMI versions, logs with FMI status and saves and restores FMU states. Its lifecycle is one
:class:`Lifecycle` value plus a reason (why it cannot step). The error contract (docs/fmu.md):

- a rejected step (non-finite or too large inputs, a bad step size, a step the model cannot take
  at that size, a communication point that does not continue the FMU's time, an input that would
  make the outputs non-finite) leaves the state unchanged and returns Error (never Discard, which
  importers take for the end of the simulation or repeat); the instance steps on once the input
  or the step is corrected, or after a saved FMU state is restored;
- an invalid parameter set is logged with status Error naming the parameter, the value and the
  valid range, and makes exitInitializationMode fail (the slave returns Error where the wrapper
  reports statuses, else raises :class:`InvalidParameters`; what status each pythonfmu wrapper makes
  of that: :mod:`fracgear.fmi.bindings`); every doStep
  then fails with Error;
- a call the FMI standard would answer with Error (a failed setFMUstate, changing a fixed
  parameter after initialisation, setting an output or an unknown value reference, a step that
  broke the model) puts the instance into the error state: it keeps its last consistent state and
  values, and every doStep fails until a valid FMU state is restored or the instance is reset.

Apart from the invalid parameter set, no callback lets an exception escape into pythonfmu.
"""
from __future__ import annotations

import enum
import math
import sys
from typing import Any

from .bindings import ERROR, OK, WARNING, Binding
from .model_description import model_description
from .spec import ModelSpec
from .state_codec import fmu_state_from_bytes, fmu_state_to_bytes

STATE_FORMAT = "fracgear-fmu-state"
STATE_VERSION = 4    # of the layout get_fmu_state writes (model, FMI version, lifecycle, reason, the solver memory)

# A step whose inputs or outputs have a magnitude (2-norm) above this is "large": the slave then keeps
# a rollback copy of the model state before stepping, so that a step that would overflow is rejected
# with the state unchanged. Far above anything physical, far below overflow (1.8e308).
LARGE = 1e100
# A step must start where the previous one ended, within STEP_START_RELATIVE·h + STEP_START_ULPS·ulp(t):
# importers compute communication points as sums or products of the step, which drift by a few ulps.
STEP_START_RELATIVE = 1e-6
STEP_START_ULPS = 16.0
_CAST = {"real": float, "integer": int, "boolean": bool, "string": str}
_DEFAULT = {"real": math.nan, "integer": 0, "boolean": False, "string": ""}
_isfinite, _hypot = math.isfinite, math.hypot
_RAISED: list = []        # instances whose exitInitializationMode raised (see exit_initialization_mode)


def _runs(vrs: list) -> tuple:
    """(slice of value references, slice of positions in `vrs`) per run of consecutive value references."""
    runs, start = [], 0
    for k in range(1, len(vrs) + 1):
        if k == len(vrs) or vrs[k] != vrs[k - 1] + 1:
            runs.append((slice(vrs[start], vrs[k - 1] + 1), slice(start, k)))
            start = k
    return tuple(runs)


class Lifecycle(enum.Enum):
    """Where an instance is; :attr:`Slave.reason` says why it cannot step (INVALID, ERROR)."""

    INSTANTIATED = "instantiated"             # values may be set; outputs are computed on demand
    INITIALISATION = "initialisation mode"
    STEPPING = "stepping"                     # initialised with a valid parameter set
    INVALID = "invalid parameters"            # initialised with an invalid parameter set
    ERROR = "error state"                     # a call the standard answers with Error; sticky


class InvalidParameters(RuntimeError):
    """Raised out of exitInitializationMode where the binding reports an invalid set there."""


class _Group:
    """One group of deferred outputs in a slave: its spec, where its values go, their casts, the output
    generation its values belong to (older than the slave's: to be computed from the model), and whether
    the started model computes it (checked: not NaN, so the large steps check it)."""

    __slots__ = ("spec", "runs", "casts", "vrs", "generation", "checked")

    def __init__(self, spec, runs, casts, vrs):
        self.spec, self.runs, self.casts, self.vrs = spec, runs, casts, vrs
        self.generation, self.checked = 0, False

    def evaluate(self, model, inputs) -> list:
        return [cast(y) for cast, y in zip(self.casts, self.spec.values(model, inputs))]


class Slave:
    """Table-driven FMU slave; combine as ``class X(Slave, Fmi2Slave)`` and set ``spec`` and ``binding``."""

    spec: ModelSpec
    binding: Binding

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # the binary passes on the status a callback returns and answers an exception with Error, keeping
        # the instance (the binaries build_fmu.py builds, fmu_src/pythonfmu_export and fmu_src/pythonfmu3_export);
        # pythonfmu's and pythonfmu3's own do not
        self.reports_status = bool(kwargs.get("reports_status"))
        spec, b = self.spec, self.binding
        self.modelName = type(self).__name__
        self.description = spec.description
        table = spec.variables
        off = b.vr_offset
        n = off + len(table)
        self._vals: list = [None] * n          # every value by value reference
        self._kinds: list = [None] * n
        self._var: dict[int, Any] = {}         # value reference -> Var
        if b.time_vr is not None:
            self._kinds[b.time_vr] = "real"
        for k, v in enumerate(table):
            self._kinds[k + off] = v.kind
            self._var[k + off] = v
            self._vals[k + off] = v.start if v.role != "output" else (0 if v.kind == "integer" else 0.0)
        self._vr = {v.name: k + off for k, v in enumerate(table)}
        self._input_slot = {k + off: v.index for k, v in enumerate(table) if v.role == "input"}
        self._inputs = [float(v.start) for v in table if v.role == "input"]
        outs = [k + off for k, v in enumerate(table) if v.role == "output"]
        deferred = [name for group in spec.deferred for name in group.names]
        n_eager = len(outs) - len(deferred)
        if [self._var[vr].name for vr in outs[n_eager:]] != deferred:
            raise ValueError(f"{spec.name}: the deferred outputs {deferred!r} must be the last outputs, in order")
        cast = [int if self._kinds[vr] == "integer" else float for vr in outs]
        # (slice of the values, slice of the output list) per run of consecutive value references: a
        # group of outputs appended to a table comes after the variables added before it; each group of
        # deferred outputs (computed when read) apart
        self._out_runs = _runs(outs[:n_eager])
        self._out_cast = cast[:n_eager]
        self._groups: list[_Group] = []
        for group in spec.deferred:
            vrs, casts = outs[n_eager:n_eager + len(group.names)], cast[n_eager:n_eager + len(group.names)]
            self._groups.append(_Group(group, _runs(vrs), casts, frozenset(vrs)))
            n_eager += len(group.names)
        self._eager = frozenset(range(n)) - frozenset(outs[len(outs) - len(deferred):])   # read without a group
        self._generation = 0                   # of the outputs: one more each time they are stored
        self._step_model, self._outputs_of, self._feedthrough = spec.step, spec.outputs, spec.feedthrough
        self._time_vr = b.time_vr
        self._of_kind = {kind: frozenset(vr for vr, x in enumerate(self._kinds) if x == kind) for kind in _CAST}
        self._parameters = [k + off for k, v in enumerate(table) if v.role == "parameter"]
        self.lifecycle = Lifecycle.INSTANTIATED
        self.reason: str | None = None
        self._start_time = spec.start_time
        self._t_comm: float | None = None   # end of the last step; None: the next step may start anywhere
        self._model = None                     # (settings key, model state) of the started model
        self._tried: str | None = None      # settings key whose start failed (logged once)
        self._outputs_stale = False            # feed-through outputs to re-evaluate for new inputs
        self._large = False                    # the last step's inputs or outputs were huge: keep a rollback copy
        self._step_ok = b.step_result(OK)      # what do_step returns for OK (made once: a per-step cost under FMI 3.0)
        self._set_time()

    # --- public helpers for drivers and tests ---------------------------------------------------
    def value_reference(self, name: str) -> int:
        """The value reference of variable `name` (ValueError naming the known ones)."""
        try:
            return self._vr[name]
        except KeyError:
            raise ValueError(f"{self.spec.name} has no variable {name!r}; known: {', '.join(self._vr)}") from None

    @property
    def model_state(self):
        """The started model's time-stepping object (the gear's stepper, a machine's state) or None."""
        return None if self._model is None else self._model[1]

    def values(self, names) -> list:
        """Current values of the variables `names` (outputs refreshed as an importer would read them)."""
        return [self._get([vr], self._kinds[vr])[0] for vr in map(self.value_reference, names)]

    def set_values(self, **values) -> None:
        """Set variables by name, with the setter of each one's type (what an importer's setX does)."""
        for name, x in values.items():
            vr = self.value_reference(name)
            self._set([vr], [x], self._kinds[vr])

    # --- logging ----------------------------------------------------------------------------------
    def _log(self, msg: str, level: int) -> None:
        """Log with FMI status `level`. Under FMI 2.0 with pythonfmu's own binary an Error also goes to
        stderr: it passes messages to the importer only with debug logging on, and a user must see why
        it failed (the binary that reports statuses passes Warning and above always)."""
        try:
            if level >= ERROR and self.binding.version == "2.0" and not self.reports_status:
                print(f"{self.spec.name} ({self.instance_name}): {msg}", file=sys.stderr, flush=True)
            self.log(msg.replace("%", "%%") if self.binding.printf_logger else msg, self.binding.status(level))
        except Exception:   # never let logging raise into pythonfmu
            pass

    def _enter_error(self, reason: str) -> None:
        """The error state: doStep fails until a valid FMU state is restored or the instance is reset."""
        if self.lifecycle is not Lifecycle.ERROR:
            self.lifecycle, self.reason = Lifecycle.ERROR, reason
        self._log(f"{reason}; the instance is in the error state and will not step until a valid FMU state "
                  "is restored (setFMUstate) or it is reset", ERROR)

    # --- values -----------------------------------------------------------------------------------
    def _set_time(self) -> None:
        if self.binding.time_vr is not None:
            self._vals[self.binding.time_vr] = self._start_time if self._t_comm is None else self._t_comm

    def _named_values(self, vals: list, inputs: list) -> dict:
        d = {self._var[vr].name: vals[vr] for vr in self._parameters}
        d["inputs"] = tuple(inputs)
        return d

    def _store_outputs(self, values: list) -> None:
        """The outputs but the deferred ones; those are then to be computed from the model when read."""
        vals = self._vals
        for dest, src in self._out_runs:
            vals[dest] = values[src]
        self._generation += 1

    def _store_group(self, group: _Group, values: list) -> None:
        vals = self._vals
        for dest, src in group.runs:
            vals[dest] = values[src]
        group.generation = self._generation

    def _stale_groups(self) -> list[_Group]:
        return [group for group in self._groups if group.generation != self._generation]

    def _fill_deferred(self, vrs=None) -> None:
        """The stale deferred groups that `vrs` reads (None: all) from the model as it is now."""
        for group in self._stale_groups():
            if vrs is None or not group.vrs.isdisjoint(vrs):
                group.generation = self._generation
                if self._model is not None:
                    try:
                        self._store_group(group, group.evaluate(self._model[1], self._inputs))
                    except Exception as e:
                        self._log(f"output evaluation failed: {type(e).__name__}: {e}", ERROR)

    def _started(self, values: list) -> None:
        """The outputs of a model just started or restored; a deferred group it gives as NaN is one it
        does not compute, which the steps' finiteness checks leave out."""
        self._store_outputs(values)
        self._fill_deferred()
        vals = self._vals
        for group in self._groups:
            group.checked = any(vals[vr] == vals[vr] for vr in group.vrs)

    def _refresh_outputs(self) -> None:
        """Outputs for the current inputs: before initialisation from a model started on demand;
        feed-through outputs after an input changed."""
        self._outputs_stale = False
        if self.lifecycle in (Lifecycle.INSTANTIATED, Lifecycle.INITIALISATION):
            self._prepare()
        if self._model is None:
            return
        try:
            values = self.spec.outputs(self._model[1], self._inputs)
            self._store_outputs([cast(y) for cast, y in zip(self._out_cast, values)])
        except Exception as e:
            self._log(f"output evaluation failed: {type(e).__name__}: {e}", ERROR)

    def _get(self, vrs, kind):
        if self._outputs_stale:
            self._refresh_outputs()
        vals = self._vals
        allowed = self._of_kind[kind]
        try:
            if not self._eager.issuperset(vrs):
                self._fill_deferred(vrs)
            if allowed.issuperset(vrs):
                return [vals[vr] for vr in vrs]
        except TypeError:
            pass
        bad = [vr for vr in vrs if vr not in allowed]
        self._log(f"get {kind}: value reference(s) {bad} are not {kind} variables", ERROR)
        return [vals[vr] if vr in allowed else _DEFAULT[kind] for vr in vrs]

    def _set(self, vrs, values, kind):
        slots, inputs, vals = self._input_slot, self._inputs, self._vals
        changed = False
        for vr, x in zip(vrs, values):
            slot = slots.get(vr)
            if slot is None:
                self._set_parameter(vr, x, kind)
                continue
            if type(x) is not float:      # inputs are stored as given; do_step rejects non-finite ones
                try:
                    x = float(x)
                except (TypeError, ValueError):
                    self._log(f"{self._var[vr].name} = {x!r} is not a number; ignored", ERROR)
                    continue
            inputs[slot] = vals[vr] = x
            changed = True
        if changed and (self._feedthrough or self.lifecycle in (Lifecycle.INSTANTIATED, Lifecycle.INITIALISATION)):
            self._outputs_stale = True    # (before initialisation: a quasi-static start depends on them)

    def _set_parameter(self, vr, x, kind):
        v = self._var.get(vr)
        if v is None or self._kinds[vr] != kind:
            self._enter_error(f"set {kind}: value reference {vr} is not a settable {kind} variable "
                              f"(value {x!r} not set)")
            return
        if v.role == "output":
            self._enter_error(f"{v.name} is an output and cannot be set (value {x!r} not set)")
            return
        try:
            x = _CAST[kind](x)
        except (TypeError, ValueError):
            self._enter_error(f"{v.name} = {x!r} is not a {kind} (value not set)")
            return
        if self.lifecycle not in (Lifecycle.INSTANTIATED, Lifecycle.INITIALISATION):
            old = self._vals[vr]
            if x == old and type(x) is type(old):
                return                    # re-applying the same value (some importers do) changes nothing
            self._enter_error(f"{v.name} is a fixed parameter and cannot be changed after initialisation "
                              f"(value {x!r} rejected, {old!r} kept)")
            return
        problem = v.check(x)
        if problem:
            self._log(f"{problem} ({self.binding.failing_call} will fail unless it is corrected)", WARNING)
        self._vals[vr] = x
        self._outputs_stale = True

    # --- the model --------------------------------------------------------------------------------
    def _prepare(self) -> str | None:
        """Start the model from the current values unless it runs with these settings already; None
        when it runs, else the reason (logged once per value set with status Error)."""
        named = self._named_values(self._vals, self._inputs)
        key = repr(named)
        problems = [p for p in (self._var[vr].check(self._vals[vr]) for vr in self._parameters) if p]
        try:
            if problems:
                raise ValueError("; ".join(problems))
            settings = self.spec.settings(named)
            if self._model is not None and self._model[0] == settings:
                return None
            model = self.spec.start(settings, self._start_time)
        except Exception as e:   # nothing may escape into pythonfmu
            reason = "invalid parameters: " + (str(e) if isinstance(e, ValueError) else f"{type(e).__name__}: {e}")
            if key != self._tried:
                self._tried = key
                self._log(reason, ERROR)
            self._model = None
            return reason
        self._model = (settings, model)
        self._started([cast(y) for cast, y in zip(self._out_cast, self.spec.outputs(model, self._inputs))])
        return None

    # --- FMI callbacks ------------------------------------------------------------------------------
    def setup_experiment(self, start_time=0.0, *args, **kwargs):
        try:
            t = float(start_time)
        except (TypeError, ValueError):
            return
        if _isfinite(t) and t != self._start_time:
            self._start_time = t
            self._model = None            # the model starts at the start time
        self._set_time()

    def enter_initialization_mode(self, *args, **kwargs):
        if self.lifecycle is Lifecycle.INSTANTIATED:
            self.lifecycle = Lifecycle.INITIALISATION

    def exit_initialization_mode(self):
        if self.lifecycle not in (Lifecycle.INSTANTIATED, Lifecycle.INITIALISATION):
            return
        reason = self._prepare()
        self._t_comm = None               # pythonfmu3 does not pass the start time: the first doStep sets it
        self._set_time()
        self._outputs_stale = False
        if reason is None:
            self.lifecycle, self.reason = Lifecycle.STEPPING, None
            return
        self.lifecycle, self.reason = Lifecycle.INVALID, reason
        if self.binding.fails_at_initialisation and self.reports_status:
            return self.binding.status(ERROR)     # exitInitializationMode returns Error
        if self.binding.fails_at_initialisation:
            # pythonfmu 0.7.0's and pythonfmu3 0.3.4's own binaries answer the exception with Fatal and release
            # (Py_XDECREF) the instance, its class and its log queue (pythonfmu3 after passing the
            # queued messages on), and release them again in freeInstance (pythonfmu3: also in reset),
            # without forgetting the pointers. Two extra references to each keep the instance alive
            # and both releases harmless: it goes on answering (every doStep fails) until it is freed.
            _RAISED.append((self, self, type(self), type(self), self.log_queue, self.log_queue))
            raise InvalidParameters(reason)

    def terminate(self):
        pass

    def do_step(self, current_time, step_size):
        try:
            return self._do_step(float(current_time), float(step_size))
        except Exception as e:   # last line of defence: nothing may escape into pythonfmu
            self._enter_error(f"doStep(t = {current_time!r}, h = {step_size!r}) failed: {type(e).__name__}: {e}")
            return self.binding.step_result(ERROR)

    def _lose_deferred(self) -> None:
        """A step broke the model: deferred outputs not yet read from the last good state cannot be had any
        more, they read NaN (the other outputs keep the values of the last good communication point)."""
        lost = self._stale_groups()
        for group in lost:
            self._store_group(group, [math.nan] * len(group.casts))
        if lost:
            names = ", ".join(name for group in lost for name in group.spec.names)
            self._log(f"the outputs {names} of the last good communication point were not read before the "
                      "failed step and read NaN", WARNING)

    def _reject(self, t, h, why) -> Any:
        self._log(f"doStep(t = {t!r}, h = {h!r}) rejected, state unchanged: {why}", ERROR)
        return self.binding.step_result(ERROR)

    def _do_step(self, t: float, h: float):
        if self.lifecycle is not Lifecycle.STEPPING:
            if self.lifecycle is Lifecycle.ERROR:
                self._log(f"cannot step: {self.reason} (error state; restore a valid FMU state or reset)", ERROR)
            elif self.lifecycle is Lifecycle.INVALID:
                self._log(f"cannot step: {self.reason}", ERROR)
            else:
                self._log("doStep called before initialisation", ERROR)
            return self.binding.step_result(ERROR)
        tc = self._t_comm
        if tc is not None and 0.0 < h < math.inf and \
                not abs(t - tc) <= STEP_START_RELATIVE * h + STEP_START_ULPS * math.ulp(tc):
            return self._reject(t, h, f"the FMU is at t = {tc!r} (a step must start where the previous one ended, "
                                      "or at the time of a restored FMU state)")
        model = self._model[1]
        inputs = self._inputs
        backup = None
        large_inputs = not _hypot(*inputs) < LARGE                # (NaN compares False)
        try:
            if self._large or large_inputs:
                if not all(map(_isfinite, inputs)):
                    names = [v.name for v in self.spec.role("input")]
                    raise ValueError(f"inputs ({', '.join(names)}) = {inputs!r} must be finite numbers")
                backup = model.get_state()
            self._step_model(model, t, h, inputs)
        except ValueError as e:
            return self._reject(t, h, e)
        except Exception as e:
            if backup is not None:
                model.set_state(backup)
            else:
                self._lose_deferred()
            self._enter_error(f"doStep(t = {t!r}, h = {h!r}) failed: {type(e).__name__}: {e}")
            return self.binding.step_result(ERROR)
        values = self._outputs_of(model, inputs)
        checked = values
        deferred = None
        if backup is not None and self._groups:      # a large step: its deferred outputs checked too
            deferred = [group.evaluate(model, inputs) for group in self._groups]
            checked = values + [y for group, ys in zip(self._groups, deferred) if group.checked for y in ys]
        if not _hypot(*checked) < LARGE:
            if not all(map(_isfinite, checked)):
                if backup is not None:
                    model.set_state(backup)
                    return self._reject(t, h, f"the outputs would not be finite (inputs {inputs!r}, step size or "
                                              "state too large for this parameter set)")
                self._lose_deferred()
                self._enter_error(f"doStep(t = {t!r}, h = {h!r}) produced non-finite outputs (inputs, step size or "
                                  "parameter magnitudes beyond the numerically usable range); the outputs keep the "
                                  "values of the last good communication point")
                return self.binding.step_result(ERROR)
            self._large = True
        else:
            self._large = large_inputs    # huge inputs may leave a huge internal state behind moderate outputs
        self._store_outputs(values)
        if deferred is not None:
            for group, ys in zip(self._groups, deferred):
                self._store_group(group, ys)
        self._t_comm = t + h
        if self._time_vr is not None:
            self._vals[self._time_vr] = self._t_comm
        return self._step_ok

    # --- typed access: the names of both FMI versions -------------------------------------------------
    def get_real(self, vrs):
        return self._get(vrs, "real")

    def get_integer(self, vrs):
        return self._get(vrs, "integer")

    def get_boolean(self, vrs):
        return self._get(vrs, "boolean")

    def get_string(self, vrs):
        return self._get(vrs, "string")

    def set_real(self, vrs, values):
        self._set(vrs, values, "real")

    def set_integer(self, vrs, values):
        self._set(vrs, values, "integer")

    def set_boolean(self, vrs, values):
        self._set(vrs, values, "boolean")

    def set_string(self, vrs, values):
        self._set(vrs, values, "string")

    get_float64, set_float64, get_int32, set_int32 = get_real, set_real, get_integer, set_integer

    # --- FMU state --------------------------------------------------------------------------------------
    def get_fmu_state(self) -> dict:
        """The instance's state as a tree of plain values and arrays (see :mod:`.state_codec`)."""
        try:
            return {
                "format": STATE_FORMAT, "version": STATE_VERSION,
                "model": self.spec.name, "fmi": self.binding.version,
                "values": {v.name: self._vals[vr] for vr, v in self._var.items() if v.role != "output"},
                "start_time": self._start_time, "time": self._t_comm,
                "lifecycle": self.lifecycle.name, "reason": self.reason,
                "model_state": None if self._model is None else self._model[1].get_state(),
            }
        except Exception as e:
            self._log(f"getFMUstate failed: {type(e).__name__}: {e}", ERROR)
            return {"format": STATE_FORMAT, "invalid": f"getFMUstate failed: {e}"}

    def set_fmu_state(self, state) -> None:
        """Restore a state from :meth:`get_fmu_state`; a state that does not fit keeps the current one
        and puts the instance into the error state (pythonfmu cannot return Error here)."""
        try:
            self._restore(state)
        except Exception as e:
            self._enter_error(f"setFMUstate failed ({type(e).__name__}: {e}), the previous state was kept")

    def _restore(self, state) -> None:
        spec, b = self.spec, self.binding
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"not a {spec.name} FMU state")
        if "invalid" in state:
            raise ValueError(state["invalid"])
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"unsupported state version {state.get('version')!r} (this FMU reads version "
                             f"{STATE_VERSION})")
        if state.get("model") != spec.name or state.get("fmi") != b.version:
            raise ValueError(f"the state belongs to {state.get('model')!r} (FMI {state.get('fmi')}), not to "
                             f"{spec.name!r} (FMI {b.version})")
        values = state["values"]
        settable = {v.name: vr for vr, v in self._var.items() if v.role != "output"}
        if set(values) != set(settable):
            raise ValueError("the state does not hold the variables of this FMU")
        start_time, time = float(state["start_time"]), state["time"]
        if not (_isfinite(start_time) and (time is None or _isfinite(float(time)))):
            raise ValueError(f"the state's time {time!r} is not finite")
        lifecycle = Lifecycle[state["lifecycle"]]
        reason = state["reason"]
        if not (reason is None or isinstance(reason, str)):
            raise ValueError("corrupt FMU state: reason")
        vals = list(self._vals)
        inputs = list(self._inputs)
        for name, vr in settable.items():
            vals[vr] = values[name]
            if vr in self._input_slot:
                inputs[self._input_slot[vr]] = float(values[name])
        model = None
        if state["model_state"] is not None:
            settings = spec.settings(self._named_values(vals, inputs))
            if self._model is not None and self._model[0].model == settings.model:
                current = self._model[1]
                backup = current.get_state()
                try:
                    current.set_state(state["model_state"])
                except Exception:
                    current.set_state(backup)
                    raise
                model = (settings, current)
            else:
                fresh = spec.start(settings, start_time)
                fresh.set_state(state["model_state"])
                model = (settings, fresh)
        # commit
        self._vals, self._inputs = vals, inputs
        self._start_time = start_time
        self._t_comm = None if time is None else float(time)
        self.lifecycle, self.reason = lifecycle, reason
        self._model = model
        self._large = True                # recomputed by the next step
        self._outputs_stale = model is None and lifecycle in (Lifecycle.INSTANTIATED, Lifecycle.INITIALISATION)
        if model is None:
            self._store_outputs([cast(0) for cast in self._out_cast])
            for group in self._groups:
                self._store_group(group, [cast(0) for cast in group.casts])
        else:
            self._started([cast(y) for cast, y in zip(self._out_cast, spec.outputs(model[1], inputs))])
        self._set_time()

    _get_fmu_state, _set_fmu_state = get_fmu_state, set_fmu_state     # the names pythonfmu calls

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return fmu_state_to_bytes(state, STATE_FORMAT)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return fmu_state_from_bytes(data, STATE_FORMAT)

    # --- modelDescription --------------------------------------------------------------------------------
    def to_xml(self, model_options=None):
        """The whole modelDescription from the table (pythonfmu's own is not used)."""
        return model_description(self.spec, self.binding, guid=self.guid,
                                 generation_tool=self.binding.generation_tool(),
                                 model_identifier=self.modelName)
