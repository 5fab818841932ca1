"""mgmpc.memo: the exact keys and the bounded, thread-safe memo the build path and checker share."""

from __future__ import annotations

import threading

import numpy as np
import scipy.sparse as sp

from mgmpc.memo import Memo, exact_key


def test_keys_are_equal_only_for_equal_inputs() -> None:
    a = np.arange(6.0).reshape(2, 3)
    assert exact_key(a, 1.5, None, "x") == exact_key(a.copy(), 1.5, None, "x")
    assert exact_key(a) != exact_key(a.reshape(3, 2))  # same bytes, other shape
    assert exact_key(a) != exact_key(a.astype(np.float32))
    assert exact_key(a) != exact_key(sp.csr_matrix(a))
    b = a.copy()
    b[1, 2] = np.nextafter(b[1, 2], np.inf)  # one ulp
    assert exact_key(a) != exact_key(b)
    assert exact_key(0.1 + 0.2) != exact_key(0.3)
    # a sequence of large arrays prints abridged: it is read item by item
    big = np.zeros(5000)
    big2 = big.copy()
    big2[2500] = 1.0
    assert repr((big,)) == repr((big2,))
    assert exact_key((big, 1)) != exact_key((big2, 1))
    s1, s2 = sp.csr_matrix(a), sp.csr_matrix(b)
    assert exact_key(s1) == exact_key(sp.csr_matrix(a.copy())) and exact_key(s1) != exact_key(s2)


def test_the_oldest_value_goes_first_and_a_repeated_key_evicts_nothing() -> None:
    m: Memo[int] = Memo(3)
    for k in range(3):
        assert m.put(bytes([k]), k) == k
    m.put(bytes([1]), 10)  # replaced, nothing dropped
    assert len(m) == 3 and m.get(bytes([0])) == 0 and m.get(bytes([1])) == 10
    m.put(bytes([3]), 3)  # drops the oldest: key 0
    assert m.get(bytes([0])) is None and [m.get(bytes([k])) for k in (1, 2, 3)] == [10, 2, 3]
    m.clear()
    assert len(m) == 0 and m.get(bytes([3])) is None


def test_threads_share_a_memo_without_losing_its_bound() -> None:
    m: Memo[int] = Memo(4)
    errors: list[BaseException] = []

    def work(seed: int) -> None:
        try:
            for i in range(3000):
                k = bytes([(seed * 7 + i) % 13])
                hit = m.get(k)
                assert hit is None or hit == k[0]
                m.put(k, k[0])
                assert len(m) <= 4
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(s,)) for s in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert len(m) == 4
