"""Hypothesis strategies for fuzzing a file reader from one valid file of its kind (tests/test_fuzz_readers.py and
the command-line cases in tests/cli/test_bad_inputs.py share them)."""

from __future__ import annotations

import fractions
import io
import json
from collections.abc import Callable, Iterator

import h5py
import numpy as np
import torch
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

# ---- valid containers with the wrong content -------------------------------------------------------------------

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


def _leaves(value: object, path: tuple = ()) -> Iterator[tuple]:
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _leaves(item, (*path, key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _leaves(item, (*path, index))
    yield path


def _replaced(value: object, path: tuple, new: object) -> object:
    if not path:
        return new
    copy = dict(value) if isinstance(value, dict) else list(value)  # type: ignore[call-overload]
    copy[path[0]] = _replaced(copy[path[0]], path[1:], new)
    return copy


def _one_value_replaced(tree: object) -> st.SearchStrategy[object]:
    """`tree` (JSON-like) with one of its values, at any depth, replaced by a value of any shape."""
    paths = list(_leaves(tree))
    return st.tuples(st.sampled_from(paths), json_values).map(lambda pair: _replaced(tree, *pair))


def json_content(valid: bytes) -> st.SearchStrategy[bytes]:
    tree = json.loads(valid)
    deep = st.integers(1, 5000).map(lambda n: b"[" * n + b"]" * n)
    return st.one_of(json_values, _one_value_replaced(tree)).map(lambda v: json.dumps(v).encode()) | deep


def jsonl_content(valid: bytes) -> st.SearchStrategy[bytes]:
    rows = [json.loads(line) for line in valid.splitlines()]
    row = st.sampled_from(rows).flatmap(_one_value_replaced) | json_values
    return st.lists(row, min_size=1, max_size=6).map(lambda rs: b"".join(json.dumps(r).encode() + b"\n" for r in rs))


def yaml_content(valid: bytes) -> st.SearchStrategy[bytes]:
    tree = yaml.safe_load(valid)
    deep = st.sampled_from([2, 50, 400]).map(lambda n: b"[" * n + b"]" * n)  # deeper: one regression case (slow)
    tricky = st.sampled_from(
        [b"a: &x [*x]", b"!!python/object:os.system {}", b"\xff\xfe\x00", b"a: b: c", b"- !!binary x"]
    )
    return st.one_of(json_values, _one_value_replaced(tree)).map(lambda v: yaml.safe_dump(v).encode()) | deep | tricky


def _torch_bytes(value: object) -> bytes:
    buffer = io.BytesIO()
    torch.save(value, buffer)
    return buffer.getvalue()


def torch_content(valid: bytes) -> st.SearchStrategy[bytes]:
    state = torch.load(io.BytesIO(valid), weights_only=True)
    learner = state["learner"]
    keys = st.sampled_from(sorted(learner))
    wrong_value = st.tuples(keys, json_values | st.just(torch.zeros(2))).map(
        lambda kv: {**state, "learner": {**learner, kv[0]: kv[1]}}
    )
    tensors_of_junk = keys.map(lambda k: {**state, "learner": {**learner, k: {"w": "not a tensor"}}})
    not_tensors = st.just({**state, "learner": fractions.Fraction(1, 3)})  # a pickle weights_only refuses
    return st.one_of(json_values, wrong_value, tensors_of_junk, not_tensors).map(_torch_bytes)


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


arrays_of_any_kind = st.tuples(
    st.sampled_from([np.uint8, np.int64, np.float32, np.float64, np.bool_, np.str_]),
    st.lists(st.integers(0, 4), max_size=3),
).map(lambda dt_shape: np.zeros(dt_shape[1], dtype=dt_shape[0]))


def npz_content(valid: bytes) -> st.SearchStrategy[bytes]:
    with np.load(io.BytesIO(valid)) as data:
        arrays = {key: data[key] for key in data.files}
    keys = st.sampled_from(sorted(arrays))
    dropped = keys.map(lambda k: {n: a for n, a in arrays.items() if n != k})
    retyped = st.tuples(keys, arrays_of_any_kind).map(lambda kv: {**arrays, kv[0]: kv[1]})
    scaled = st.tuples(keys, st.sampled_from([-1, 2**40, np.nan])).map(
        lambda kv: {**arrays, kv[0]: np.full_like(arrays[kv[0]], kv[1]) if arrays[kv[0]].dtype.kind == "f" else
                    np.full(arrays[kv[0]].shape, kv[1] if kv[1] == kv[1] else 0, dtype=np.int64)}
    )  # fmt: skip
    return st.one_of(dropped, retyped, scaled).map(npz_bytes)


def _hdf5_names(valid: bytes) -> list[str]:
    names: list[str] = []
    with h5py.File(io.BytesIO(valid), "r") as file:
        file.visititems(lambda name, item: names.append(name) if isinstance(item, h5py.Dataset) else None)
    return sorted(names)


def _hdf5_edit(valid: bytes, name: str, edit: str) -> bytes:
    """`valid` with dataset `name` removed, retyped, cut short by one element, or replaced by text."""
    buffer = io.BytesIO(valid)
    with h5py.File(buffer, "r+") as file:
        old = np.asarray(file[name][()])
        del file[name]
        if edit == "retyped":
            numeric = old.dtype.kind in "biuf"
            file[name] = old.astype(np.int8 if old.dtype.kind == "f" else np.float64) if numeric else np.zeros(3)
        elif edit == "reshaped":
            file[name] = old.reshape(-1)[:-1] if old.size and old.dtype.kind in "biuf" else np.zeros(3)
        elif edit == "text":
            file[name] = "text"
    return buffer.getvalue()


def hdf5_content(valid: bytes) -> st.SearchStrategy[bytes]:
    names = _hdf5_names(valid)
    edits = st.sampled_from(["removed", "retyped", "reshaped", "text"])
    return st.tuples(st.sampled_from(names), edits).map(lambda pair: _hdf5_edit(valid, *pair))


def no_content(valid: bytes) -> st.SearchStrategy[bytes]:
    """An .rrd's content is Rerun's own encoding: only its bytes are fuzzed."""
    return st.just(valid[:4] + b"\x00" * 12 + valid[16:])


# ---- any input ----------------------------------------------------------------------------------------------


def _flipped(valid: bytes, flips: list[int]) -> bytes:
    data = bytearray(valid)
    for bit in flips:
        data[(bit // 8) % len(data)] ^= 1 << (bit % 8)
    return bytes(data)


def inputs(valid: bytes, content: st.SearchStrategy[bytes]) -> st.SearchStrategy[bytes]:
    """Random bytes, truncations of every length class, bit flips, and valid containers of the wrong content."""
    size = len(valid)
    return st.one_of(
        st.binary(max_size=2048),
        st.integers(0, size).map(lambda n: valid[:n]),
        st.integers(0, max(size.bit_length() - 1, 0)).map(lambda k: valid[: 1 << k]),  # 1, 2, 4, ... bytes
        st.integers(1, 64).map(lambda k: valid[: max(size - k, 0)]),  # a few bytes short of whole
        st.lists(st.integers(0, 8 * size - 1), min_size=1, max_size=8).map(lambda flips: _flipped(valid, flips)),
        content,
    )


def run_property(check: Callable[[bytes], None], strategy: st.SearchStrategy[bytes], examples: int,
                 derandomize: bool) -> None:  # fmt: skip
    """`check` on `examples` inputs drawn from `strategy`; derandomized, the same inputs every run (CI)."""
    unhealthy = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example]

    @settings(max_examples=examples, derandomize=derandomize, database=None, deadline=None, print_blob=True,
              suppress_health_check=unhealthy)  # fmt: skip
    @given(strategy)
    def property_holds(data: bytes) -> None:
        check(data)

    property_holds()
