"""Programs traced once per machine (`jaxwalk._sim._programs.cached_jit`): a
second process loads the exported program instead of tracing, with the same
results; every static value is in the key; what cannot be keyed or read is
traced as `eqx.filter_jit` traces it."""

import dataclasses
import functools
import os
import sys
import threading

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwalk
from jaxwalk import rollout
from jaxwalk.internal import cached_jit, call_key

CFG = "configs/compass.toml"


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """The trace cache in a folder of this test (`traced/` under a compile cache
    folder of its own, as the trace cache finds it), while XLA's compiled
    programs stay in the run's compile cache: there the tests share one
    compiled rollout (the folder is in XLA's compile options, so a compile cache
    folder of each test's own would compile it again in each)."""
    programs = sys.modules[cached_jit.__module__]
    monkeypatch.setattr(programs, "_cache_dir", lambda: str(tmp_path))
    monkeypatch.delenv("JAXWALK_TRACE_CACHE", raising=False)
    return tmp_path / "traced"


def _short_walk():
    cfg = jaxwalk.load_config(CFG)
    opts = dataclasses.replace(cfg.options, t_max=0.3, stop_when_periodic=False)
    return cfg.model(), jnp.asarray(cfg.initial_state()), opts.traced()


def _counting(fun):
    """A new process's `cached_jit(fun)`, counting the traces of `fun`."""
    prog = cached_jit(fun)
    traces = []

    @functools.wraps(fun)  # named as `fun`: the same program as `fun`'s own trace
    def traced_fun(*a, **k):
        traces.append(1)
        return fun(*a, **k)

    prog.fun = traced_fun  # traced through, under `fun`'s own key
    prog.jitted = eqx.filter_jit(traced_fun)
    return prog, traces


def _same(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(x, y, equal_nan=True)
                                      for x, y in zip(la, lb))


def test_a_second_process_loads_the_program_and_traces_nothing(folder):
    model, y0, opts = _short_walk()
    first, t1 = _counting(rollout)
    a = jax.device_get(first(model, y0, opts, jnp.asarray(0), jnp.asarray(0.0)))
    assert t1 == [1] and len(list(folder.iterdir())) == 1  # traced once, kept
    second, t2 = _counting(rollout)
    b = jax.device_get(second(model, y0, opts, jnp.asarray(0), jnp.asarray(0.0)))
    assert t2 == []  # loaded: nothing traced
    assert _same(a, b)
    # the same program as a direct trace: a rollout's every array bit for bit
    # (measured; XLA compiles the exported StableHLO as it compiles the trace's)
    direct = jax.device_get(eqx.filter_jit(rollout)(model, y0, opts, jnp.asarray(0),
                                                    jnp.asarray(0.0)))
    assert _same(a, direct)
    assert int(a.n_accepted) > 100
    # new values of the traced arguments run the loaded program
    c = jax.device_get(second(model, y0 * 1.01, opts, jnp.asarray(0), jnp.asarray(0.0)))
    assert t2 == [] and not np.array_equal(c.section_y, b.section_y)


# JAX's timed events in this process (traces, lowerings, compilations), with the
# thread each ran on: another test's prefetch may still compile in its own
_EVENTS = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, duration, **kw: _EVENTS.append((threading.get_ident(), event)))


def test_a_prefetched_program_is_the_one_the_call_runs(folder):
    # A prefetch (in a thread of its own, from zeros of the call's shapes) traces
    # and compiles the program; the call with the real values then runs it:
    # nothing traced, lowered, compiled or read from the compile cache by the
    # call, and the same bits as a program the call makes itself.
    model, y0, opts = _short_walk()
    args = (model, y0, opts, jnp.asarray(0), jnp.asarray(0.0))
    zeros = (model, jnp.zeros_like(y0), opts, jnp.asarray(0), jnp.asarray(0.0))
    prog, traces = _counting(rollout)
    prog.prefetch(*zeros)
    a = jax.device_get(prog(*args))  # at once: the call waits for the thread
    assert traces == [1] and len(list(folder.iterdir())) == 1 and prog._ready == {}
    other, t2 = _counting(rollout)  # another process: the file read back
    b = jax.device_get(other(*args))
    assert t2 == [] and _same(a, b) and int(a.n_accepted) > 100
    # the thread done, the call does nothing but run the program
    again, t3 = _counting(rollout)
    again.prefetch(*zeros)
    (thread,) = again._ready.values()
    thread.join()
    before = len(_EVENTS)
    assert _same(a, jax.device_get(again(*args)))
    mine = [e for t, e in _EVENTS[before:] if t == threading.get_ident()]
    assert t3 == [] and mine == []
    # a prefetch that fails in its thread (a state of the wrong shape): the call
    # of that key meets the error itself, and a call of another key is left to
    # itself
    fourth, _ = _counting(rollout)
    fourth.prefetch(model, y0[:3], opts, jnp.asarray(0), jnp.asarray(0.0))
    assert _same(a, jax.device_get(fourth(*args)))
    for t in list(fourth._ready.values()):
        t.join()
    with pytest.raises(Exception):
        fourth(model, y0[:3], opts, jnp.asarray(0), jnp.asarray(0.0))


def test_every_static_value_and_shape_is_in_the_key():
    model, y0, opts = _short_walk()
    args = (model, y0, opts)
    key = call_key(rollout, args, {})
    assert key is not None and key == call_key(rollout, args, {})
    # the traced values are not in it
    assert call_key(rollout, (model, y0 + 1.0, opts), {}) == key
    others = [
        (model, y0, dataclasses.replace(opts, solver="tsit5")),  # a static option
        (model, y0[:-1], opts),  # a shape
        (model, y0.astype(jnp.float32), opts),  # a dtype
        (model, y0, dataclasses.replace(opts, rtol=1e-6)),  # a Python float: static
        (dataclasses.replace(model, structure=dataclasses.replace(model.structure,
                                                                  name="other")), y0, opts),  # a static field
    ]
    keys = [call_key(rollout, a, {}) for a in others]
    assert None not in keys and len({key, *keys}) == len(others) + 1
    # a value without exact text, or a function that is not jaxwalk's: no key
    assert call_key(rollout, (model, y0, opts), {"f": lambda v: v}) is None
    assert call_key(lambda *a: a, args, {}) is None


def test_a_damaged_file_is_traced_again_and_rewritten(folder):
    model, y0, opts = _short_walk()
    prog, _ = _counting(rollout)
    a = jax.device_get(prog(model, y0, opts, jnp.asarray(0), jnp.asarray(0.0)))
    (path,) = folder.iterdir()
    path.write_bytes(b"not a program")
    again, traces = _counting(rollout)
    b = jax.device_get(again(model, y0, opts, jnp.asarray(0), jnp.asarray(0.0)))
    assert traces == [1] and _same(a, b)
    third, traces = _counting(rollout)
    third(model, y0, opts, jnp.asarray(0), jnp.asarray(0.0))
    assert traces == [] and [p.name for p in folder.iterdir()] == [path.name]


def test_off_writes_nothing(folder, monkeypatch):
    monkeypatch.setenv("JAXWALK_TRACE_CACHE", "0")
    model, y0, opts = _short_walk()
    prog, traces = _counting(rollout)
    prog(model, y0, opts, jnp.asarray(0), jnp.asarray(0.0))
    assert traces == [1] and not os.path.exists(folder)
