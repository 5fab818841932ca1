"""A CasADi Function evaluated into preallocated numpy buffers (``Function.buffer``).

Calling a CasADi Function from Python converts every argument to a DM and every result back
(measured on the vehicle's linearisation, 155 variables: 0.050 ms per call, of which 0.013 ms is
the evaluation itself). :class:`BufferedFunction` binds numpy arrays to the Function's inputs and
outputs once; a call copies the arguments in, runs the evaluation and returns copies of the
outputs, so nothing a caller keeps is overwritten by the next call.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["BufferedFunction"]


class BufferedFunction:
    """``fn(*args)`` for dense numeric arguments and outputs, through a CasADi buffer.

    Arguments of another size than the Function's inputs are handed to the Function as they
    are (its own conversion and its own errors). Pickled without the buffers.

    Parameters
    ----------
    fn : casadi.Function
        The function (dense column vectors in and out; outputs with a sparsity are returned as
        their nonzeros).
    """

    def __init__(self, fn: Any) -> None:
        self.fn = fn
        self._buf: Any = None

    def _bind(self) -> None:
        """Allocate the buffers (at the first call: the controller may never evaluate)."""
        fn = self.fn
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        buf, self._trigger = fn.buffer()
        for i, a in enumerate(self._args):
            if a.size:  # an empty one is never read
                buf.set_arg(i, a.data)
        for i, o in enumerate(self._outs):
            if o.size:  # nor written
                buf.set_res(i, o.data)
        self._buf = buf

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """The outputs (copies, flat) at ``args``.

        Parameters
        ----------
        *args : numpy.ndarray
            One array per input, of the input's number of nonzeros.

        Returns
        -------
        list of numpy.ndarray
        """
        if self._buf is None:
            self._bind()
        if len(args) != len(self._args) or any(np.size(a) != d.size
                                                for a, d in zip(args, self._args, strict=False)):
            got = self.fn(*args)
            return [np.asarray(o, float).reshape(-1)
                    for o in (got if isinstance(got, (list, tuple)) else [got])]
        for dst, src in zip(self._args, args, strict=True):
            dst[:] = np.ravel(src)
        self._trigger()
        return [o.copy() for o in self._outs]

    def __getstate__(self) -> dict[str, Any]:
        """The Function only (buffers and memory views do not pickle)."""
        return {"fn": self.fn, "_buf": None}
