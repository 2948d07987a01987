"""The condensing of :mod:`atlas_mpc.condensing` in compiled C (``csrc/condense.c``).

The C kernel computes exactly what :meth:`CondensedQp._condense_numpy` does (the same
products, in another summation order: equal to rounding, tested to 1e-12) on the same
buffers: ``T`` and ``t`` are the condensing's own arrays, so the step's expansion
``Δw = T ΔU + t`` reads what the kernel wrote. It walks the stage structure the NumPy
code leaves to dense products: each row of ``T`` is written only up to the inputs it
can depend on (``Δx_k`` on ``Δu_0 … Δu_{k−1}``), ``A_k`` is applied by its nonzeros,
``S T`` runs over ``S``'s nonzeros and those prefixes, and ``R_cᵀ R_c`` over the rows'
prefixes, four rows at a time.

The kernel is built once per source and flags into the compile cache
(:func:`atlas_mpc.codegen.compiled_library`) and loaded with :mod:`ctypes`; its one
argument is a struct of sizes and pointers, declared here (:data:`FIELDS`) and written
into the C source, so the two cannot disagree. The pointers are bound once, to
preallocated arrays; a call copies its inputs into them.
"""

from __future__ import annotations

import ctypes
from importlib import resources

import numpy as np

from atlas_mpc.codegen import compiled_library

#: -O3 vectorises the kernel's prefix loops; -march=native lets them use the CPU's
#: widest vectors (0.16 against 0.23 ms with SSE2 alone on this machine's AVX2). The
#: compile cache keys such a library by the CPU (codegen.host_signature).
FLAGS = ("-O3", "-march=native")

_INT, _DOUBLE, _IN_INT, _IN, _OUT = "int", "double", "const int *", "const double *", "double *"

#: The kernel's argument, field by field (name, C type), in the struct's order.
FIELDS: tuple[tuple[str, str], ...] = (
    *((n, _INT) for n in ("N", "nx", "nu", "n_w", "n_S", "n_r", "n_jr", "n_a", "n_path",
                          "n_rows")),
    ("rho", _DOUBLE),
    *((n, _IN_INT) for n in ("ax_ptr", "ax_i", "ax_j", "ax_nz", "bu_ptr", "bu_i", "bu_j",
                             "bu_nz", "x_start", "dyn_rows", "init_rows", "s_ptr", "s_col",
                             "s_src", "t_len", "p_len", "h_order", "path_rows", "sel")),
    *((n, _IN) for n in ("lbg", "lo_const", "hi_const", "jr_nz", "r", "a_nz", "g", "w")),
    *((n, _OUT) for n in ("T", "t", "P", "off", "H", "q", "lo", "hi")),
)  # fmt: skip

_CTYPES = {_INT: ctypes.c_int, _DOUBLE: ctypes.c_double}


class _Args(ctypes.Structure):
    _fields_ = [(n, _CTYPES.get(t, ctypes.c_void_p)) for n, t in FIELDS]


def source() -> bytes:
    """The kernel's C source with the struct of :data:`FIELDS` written in."""
    members = "\n".join(f"    {t}{'' if t.endswith('*') else ' '}{n};" for n, t in FIELDS)
    struct = f"typedef struct {{\n{members}\n}} cond_t;"
    text = resources.files("atlas_mpc").joinpath("csrc/condense.c").read_text("utf-8")
    return text.replace("/*@STRUCT@*/", struct).encode()


class CompiledCondensing:
    """The kernel bound to one :class:`~atlas_mpc.condensing.CondensedQp`'s layout.

    Use :func:`load`, which returns None (and the reason) where no kernel can be built.
    """

    def __init__(self, lib_path, cq) -> None:
        self._lib = ctypes.CDLL(str(lib_path))
        self._fn = self._lib.atlas_condense
        self._fn.argtypes = [ctypes.POINTER(_Args)]
        self._fn.restype = ctypes.c_int
        M = cq.N * cq.nu
        n_S = cq._S.shape[0]
        ints, doubles = _layout(cq)
        #: per-call inputs (copied in) and outputs (the caller reads them)
        self.inputs = {
            "jr_nz": np.zeros(cq._jr.nnz), "r": np.zeros(cq.n_r),
            "a_nz": np.zeros(cq._n_a), "g": np.zeros(cq.problem.lbg.size),
            "w": np.zeros(cq.n_w),
        }  # fmt: skip
        self.H = np.zeros((M, M), order="F")
        outputs = {
            "T": cq._T, "t": cq._t, "P": np.zeros((n_S, M)), "off": np.zeros(n_S),
            "H": self.H, "q": np.zeros(M), "lo": np.zeros(cq.n_rows),
            "hi": np.zeros(cq.n_rows),
        }  # fmt: skip
        self.outputs = outputs
        # every array the struct points into is kept here, alive as long as the kernel
        self._keep = {**ints, **doubles, **self.inputs, **outputs}
        if not (cq._T.flags.c_contiguous and cq._t.flags.c_contiguous):
            raise ValueError("the condensing's T and t must be C-contiguous")
        sizes = {"N": cq.N, "nx": cq.nx, "nu": cq.nu, "n_w": cq.n_w, "n_S": n_S, "n_r": cq.n_r,
                 "n_jr": cq._jr.nnz, "n_a": cq._n_a, "n_path": cq.path_rows.size,
                 "n_rows": cq.n_rows, "rho": cq.rho}  # fmt: skip
        self._args = _Args(**sizes, **{k: v.ctypes.data for k, v in self._keep.items()})
        self._ref = ctypes.byref(self._args)
        self._rows = self._lib.atlas_rows
        self._rows.argtypes = [ctypes.POINTER(_Args), *[ctypes.c_void_p] * 3, ctypes.c_int]
        self._rows.restype = ctypes.c_int
        self._x = np.zeros(M)
        self._y, self._v = np.zeros(cq.n_w), np.zeros(cq.n_rows)
        self._xyv = [a.ctypes.data for a in (self._x, self._y, self._v)]

    def __call__(self, jr_nz, r, a_nz, g, w):
        """``H`` (upper triangle, column-major), ``q``, ``C``, ``lo``, ``hi``, as
        :meth:`CondensedQp._condense_numpy` returns them (the arrays are overwritten by
        the next call)."""
        i = self.inputs
        i["jr_nz"][:] = jr_nz
        i["r"][:] = r
        i["a_nz"][:] = a_nz
        i["g"][:] = g
        i["w"][:] = w
        self._fn(self._ref)
        o = self.outputs
        return self.H, o["q"], o["P"][o["P"].shape[0] - o["lo"].size :], o["lo"], o["hi"]

    def rows(self, x: np.ndarray, add_t: bool) -> tuple[np.ndarray, np.ndarray]:
        """``(T x (+ t), C x)`` of the last condensed QP, by the stage structure and
        ``S``'s nonzeros (``C x = S_c T x``); the arrays are overwritten by the next
        call."""
        self._x[:] = x
        self._rows(self._ref, *self._xyv, int(add_t))
        return self._y, self._v


def _layout(cq) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The kernel's constant index arrays (int32) and constant doubles, from the
    condensing's maps."""
    pr, N, nx, nu = cq.problem, cq.N, cq.nx, cq.nu
    n_w = cq.n_w
    # A_k by its nonzeros: stage, local row and column, position in A's nonzeros
    flat = cq._ax_flat
    k_a, rem = np.divmod(flat, nx * nx)
    i_a, j_a = np.divmod(rem, nx)
    order = np.lexsort((j_a, i_a, k_a))
    ax_ptr = np.searchsorted(k_a[order], np.arange(N + 1))
    # B_k: its T positions hold the row (in w) and the column (k n_u + j)
    bu_row, bu_col = np.divmod(cq._bu_T_flat, N * nu)
    k_b = bu_col // nu
    x_start = pr.x_index[:, 0]
    order_b = np.argsort(k_b, kind="stable")
    bu_ptr = np.searchsorted(k_b[order_b], np.arange(N + 1))
    # prefix lengths: Δx_k depends on Δu_0 … Δu_{k−1}, Δu_k is its own column block
    t_len = np.zeros(n_w, dtype=np.int64)
    for k in range(N + 1):
        t_len[pr.x_index[k]] = k * nu
    for k in range(N):
        t_len[pr.u_index[k]] = (k + 1) * nu
    S = cq._S
    p_len = np.array([t_len[S.indices[a:b]].max(initial=0)
                      for a, b in zip(S.indptr[:-1], S.indptr[1:], strict=True)])  # fmt: skip
    # S's nonzeros: J_r's, then A's path nonzeros (offset by J_r's count), then ones
    s_src = np.concatenate([cq._s_jr, cq._n_jr_all + cq._s_ap,
                            np.full(cq._sel.size, cq._n_jr_all + cq._n_a)])  # fmt: skip
    ints = {
        "ax_ptr": ax_ptr, "ax_i": i_a[order], "ax_j": j_a[order],
        "ax_nz": cq._ax_nz[order], "bu_ptr": bu_ptr,
        "bu_i": (bu_row - x_start[k_b + 1])[order_b], "bu_j": (bu_col % nu)[order_b],
        "bu_nz": cq._bu_nz[order_b], "x_start": x_start, "dyn_rows": cq._dyn_flat,
        "init_rows": cq.init_rows, "s_ptr": S.indptr, "s_col": S.indices, "s_src": s_src,
        "t_len": t_len, "p_len": p_len, "h_order": np.argsort(p_len[: cq.n_r], kind="stable"),
        "path_rows": cq.path_rows, "sel": cq._sel,
    }  # fmt: skip
    ints = {k: np.ascontiguousarray(v, dtype=np.intc) for k, v in ints.items()}
    named = (("lbg", pr.lbg), ("lo_const", cq._lo_const), ("hi_const", cq._hi_const))
    doubles = {k: np.ascontiguousarray(v, dtype=float) for k, v in named}
    return ints, doubles


def load(cq) -> tuple[CompiledCondensing | None, str]:
    """The compiled kernel for ``cq`` and "", or None and why it is not available."""
    lib = compiled_library("atlas_mpc_condense", source(), FLAGS)
    if isinstance(lib, str):
        return None, lib
    try:
        return CompiledCondensing(lib, cq), ""
    except OSError as exc:
        return None, f"loading {lib} failed ({exc})"
