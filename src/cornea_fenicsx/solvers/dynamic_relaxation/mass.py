"""The fictitious mass M of dynamic relaxation (`solver.py` has the dynamics it enters).

Every rule is scaled so that λ_max(M⁻¹K)Δt² stays below 4, the stability limit of the
central-difference scheme, K = ∂T/∂u the tangent that the caller's ``tangent(u, K)`` assembles
into ``tangent_matrix`` (the mass calls ``K.zeroEntries()`` before and ``K.assemble()`` after
it). Only the masses built from it ("gershgorin", "block") and their Lanczos scaling use it.

Fictitious mass (``options.mass``)
----------------------------------
``"gershgorin"``  m_ii = safety · (Δt²/4) · Σ_j |K_ij|, from the local CSR rows of the tangent
    (petsc4py does not wrap MatGetRowSumAbs). By Gershgorin's theorem every eigenvalue λ of
    M⁻¹K then satisfies λΔt² ≤ 4/safety < 4, the stability limit of the scheme (its
    characteristic polynomial z² − (1 + a − bλ) z + a, a = (2 − cΔt)/(2 + cΔt),
    b = 2Δt²/(2 + cΔt), has |z| ≤ 1 iff λΔt² ≤ 4, for any 0 ≤ cΔt < 2). Since M ∝ Δt², the
    iterates do not depend on Δt at all: Δt = 1 is the natural choice. Rows that are entirely
    zero get the largest mass of the system (their residual should be zero anyway).
``"block"``  a block-diagonal mass, the tangent's own diagonal blocks scaled by one number:
    M = s B, B = blockdiag(K_II) over the caller's blocks I (``mass_blocks``: a global block id
    per local dof; a block may span ranks: its home rank gathers, inverts and sends back its
    rows, so M is the same on any partition), s = safety · (Δt²/4) · ‖B⁻¹K‖_∞ (computed as the
    largest row sum of |B⁻¹K| from a MatMatMult, max over ranks).
    Since ρ(B⁻¹K) ≤ ‖B⁻¹K‖_∞, again λΔt² ≤ 4/safety for every eigenvalue of M⁻¹K — the same
    guarantee as Gershgorin's, of which this is the block form (with 1×1 blocks it is the Jacobi
    diagonal under one scale factor). Worth it when whole blocks of dofs are stiffly coupled:
    the cornea adapter uses the node columns through the thickness, where the thin, nearly
    incompressible shell is stiffest, and the condition number of M⁻¹K drops ~10×
    (docs/dynamic-relaxation.md). A block that is not positive definite (a state past a
    material instability) falls back to its Gershgorin diagonal. M and M⁻¹ are block-diagonal
    AIJ Mats on the vectors' layout (one MatMult each per iteration); ``mass`` holds the
    diagonal of M for inspection. The ∞-norm bound is safe but loose (on the cornea it puts
    λ_maxΔt² near 0.6, not 3.6): use it with ``mass_scale = "lanczos"``.
``"cfl"``  the caller's lumped mass (the paper's rule ρ_e = E_e Δt²/h_e², row-lumped), given as
    ``cfl_mass``: either a Vec (fixed; refreshes are no-ops) or a callable ``cfl_mass(u, m)``
    that fills the Vec ``m`` (called at the start of each solve and at every refresh). Its
    entries must be positive; its stability is the caller's responsibility.

Mass scale (``options.mass_scale``)
-----------------------------------
``"bound"``    the masses above as they are: stable by a norm bound, whatever the spectrum.
``"lanczos"``  after each assembly of a tangent-based mass M₀ (Gershgorin, or the bare blocks
    B for "block"), ``lanczos_steps`` Lanczos steps on M₀⁻¹K (self-adjoint in the M₀ inner
    product; one tangent product each, started from the sign pattern of the residual: rough,
    zero on Dirichlet rows, the same on any partition) estimate θ ≈ λ_max(M₀⁻¹K) from below,
    and the mass becomes M = c M₀ with c = safety · (Δt²/4) · θ, so that λ_max(M⁻¹K)Δt² ≈
    4/safety: the heaviest stable mass becomes the lightest one, and the slow modes, whose
    ω₀Δt sets the iteration count, speed up by 1/√c. For "gershgorin" c ≤ 1 (never heavier
    than the rigorous mass). Ritz values converge to λ_max from below, and fast for the top of
    the spectrum; the safety factor covers the small remaining gap, and the on-growth rule (a)
    of `solver.py` catches what it does not: when it fires, the Rayleigh quotient ω² it saw
    times the current c is a lower bound of λ_max(M₀⁻¹K), and c never drops below the c that
    puts it at the bound again. ``mass_scale = "lanczos"`` with mass="cfl" is rejected.
"""

from __future__ import annotations

import math
from typing import Callable, Optional, Union

import numpy as np

from mpi4py import MPI
from petsc4py import PETSc

from ...errors import InputError
from .block_layout import BlockLayout, check_block_ids
from .options import DynamicRelaxationOptions

TangentFn = Callable[[PETSc.Vec, PETSc.Mat], None]
MassFn = Callable[[PETSc.Vec, PETSc.Vec], None]


class NonFiniteTangent(ArithmeticError):
    """The tangent (for the mass) holds NaN/Inf; raised collectively, ends the solve."""


def _abs_row_sums(ai: np.ndarray, av: np.ndarray) -> np.ndarray:
    """Σ_j |A_ij| of every local row of a CSR matrix (ai, ·, av)."""
    nloc = len(ai) - 1
    rows = np.repeat(np.arange(nloc), np.diff(ai))
    return np.bincount(rows, weights=np.abs(av), minlength=nloc)


def assemble_tangent(tangent: TangentFn, K: PETSc.Mat, u: PETSc.Vec) -> None:
    """K = the tangent at u. NonFiniteTangent on every rank if any rank's has a NaN/Inf (a
    collapsed element: no mass can be built, the solve has failed). The test is K's Frobenius
    norm (NaN and Inf propagate through its sum, reduced over the ranks), not a copy of its
    CSR arrays: 12 bytes a nonzero, the peak of a V-cycle refresh at 255k dofs."""
    K.zeroEntries()
    tangent(u, K)
    K.assemble()
    if not math.isfinite(K.norm(PETSc.NormType.FROBENIUS)):
        raise NonFiniteTangent("tangent is not finite")


class ScaledMass:
    """What every tangent-based mass keeps of its scale M = c M₀: c (``scale``), the floor that
    the on-growth rule (a) learns, and the lowest Ritz value of its last Lanczos estimate."""

    def __init__(self, options: DynamicRelaxationOptions):
        self.options = options
        self.factor = options.stability_factor  # safety (1 + 2β) of the current β
        self.scale = 1.0
        self.scale_floor = 0.0  # a lower bound of the Lanczos scale learnt from instabilities
        self.slowdown = 1.0  # the factor of a step taken back in the current scale (`slow_down`)
        self.ready = False
        self._ritz_min = math.nan  # the lowest Ritz value of M₀⁻¹K at the last Lanczos estimate

    @property
    def lowest_frequency(self) -> float:
        """ω₀ = √λ_min(M⁻¹K) from the lowest Ritz value of the last Lanczos estimate (an
        estimate from above); nan without one."""
        return math.sqrt(self._ritz_min / self.scale)

    def slow_down(self, factor: float) -> bool:
        """Make M heavier by `factor` until its next assembly (`slowdown` records it), if this
        mass can be scaled in place; whether it was (the diagonal and block masses: no, their
        bounds are rigorous)."""
        return False

    def assemble_for_solve(self, u: PETSc.Vec, r: PETSc.Vec) -> None:
        """The mass a solve starts with: `assemble`'s (the V-cycle mass may keep its
        hierarchy)."""
        self.assemble(u, r)

    def raise_scale_floor(self, omega_dt_sq: float) -> None:
        """Rule (a) fired with ω²Δt² = omega_dt_sq: ω²·c is a lower bound of λ_max(M₀⁻¹K),
        so keep the next Lanczos scale at or above the c that puts it at the bound."""
        own_scale = self.scale / self.slowdown  # not that of a step taken back
        floor = own_scale * omega_dt_sq * self.factor / 4.0
        self.scale_floor = max(self.scale_floor, floor)


class FictitiousMass(ScaledMass):
    """The mass M of one DynamicRelaxation (see the module docstring), on the vectors' layout.

    diag      the diagonal of M (a Vec; for "block" for inspection only, M is ``block[0]``).
    block     (M, M⁻¹) as block-diagonal AIJ Mats for mass="block", else None.
    blocks    the BlockLayout of mass="block", built at the first assembly.
    scale     mass_scale="lanczos": the factor c of the last assembly (1 otherwise).
    ready     a complete mass exists (from an earlier solve, for mass_per_solve=false).
    It owns diag, its inverse and the block Mats; ``close()`` destroys them (the caller's
    tangent matrix and CFL Vec stay the caller's).
    """

    def __init__(self, options: DynamicRelaxationOptions, tangent: Optional[TangentFn],
                 tangent_matrix: Optional[PETSc.Mat], cfl_mass: Union[PETSc.Vec, MassFn, None],
                 block_ids: Optional[np.ndarray]):
        if options.mass in ("gershgorin", "block"):
            if tangent is None or tangent_matrix is None:
                raise InputError("tangent", f'mass="{options.mass}" needs tangent and tangent_matrix')
            if options.mass == "block" and block_ids is None:
                raise InputError("mass_blocks", 'mass="block" needs a block id per local dof')
        elif cfl_mass is None:
            raise InputError("cfl_mass", 'mass="cfl" needs a Vec or a callable cfl_mass(u, m)')
        super().__init__(options)
        self.tangent = tangent
        self.K = tangent_matrix
        self.cfl_mass = cfl_mass
        self.diag: Optional[PETSc.Vec] = None
        self._inv_diag: Optional[PETSc.Vec] = None  # 1/diag; unused (zero) for "block"
        self._block_ids = None if block_ids is None else check_block_ids(block_ids)
        self.blocks: Optional[BlockLayout] = None
        self.block = None

    @property
    def stability_bound(self) -> float:
        """The bound on ω²Δt² that the mass guarantees: 4/stability_factor for the tangent-based
        masses; a caller's CFL mass guarantees nothing, so there only the stability limit 4."""
        return 4.0 / self.factor if self.options.mass in ("gershgorin", "block") else 4.0

    def fit(self, u: PETSc.Vec) -> bool:
        """Make the mass's vectors match u's layout; False if they had to be (re)created (then
        there is no mass to reuse)."""
        if self.diag is not None and self.diag.getSizes() == u.getSizes():
            return True
        self.diag = u.duplicate()
        self._inv_diag = u.duplicate()
        self._destroy_block()
        return False

    # -- products --------------------------------------------------------------------------
    def apply_inverse(self, r: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = M⁻¹ r."""
        if self.block is None:
            out.pointwiseMult(self._inv_diag, r)
        else:
            self.block[1].mult(r, out)

    def apply(self, x: PETSc.Vec, out: PETSc.Vec) -> None:
        """out = M x."""
        if self.block is None:
            out.pointwiseMult(self.diag, x)
        else:
            self.block[0].mult(x, out)

    def momentum(self, v: PETSc.Vec, p: PETSc.Vec) -> bool:
        """p = M v (after a new mass, the solver's momentum); True: it could be formed."""
        self.apply(v, p)
        return True

    # -- assembly --------------------------------------------------------------------------
    def assemble(self, u: PETSc.Vec, r: PETSc.Vec) -> None:
        """The mass at u; r = residual at u (the start of the Lanczos estimate). Until it has
        succeeded the mass is not ``ready`` (a NonFiniteTangent leaves it half-built)."""
        self.ready = False
        self._ritz_min = math.nan
        o = self.options
        lanczos = o.mass_scale == "lanczos" and o.mass != "cfl"
        self._assemble_rigorous(u, bound=not lanczos)
        self.scale = 1.0
        if lanczos:
            self._scale_by_lanczos(u, r)
        self.ready = True

    def stiffen(self, omega_dt_sq: float) -> None:
        """Rule (a) fired: these masses are rebuilt from the tangent instead (None)."""
        return None

    def _bound_factor(self) -> float:
        o = self.options
        return self.factor * o.time_step**2 / 4.0

    def _scale_by_lanczos(self, u: PETSc.Vec, r: PETSc.Vec) -> None:
        """M = c M₀, c from the Lanczos estimate of λ_max(M₀⁻¹K)."""
        o = self.options
        lam = self._lanczos_lambda_max(r)
        if lam is None or not lam > 0:  # e.g. r = 0: keep (or make) the rigorous mass
            if o.mass == "block":
                self._assemble_rigorous(u, bound=True)
            return
        c = max(self._bound_factor() * lam, self.scale_floor)
        if o.mass == "gershgorin":
            c = min(c, 1.0)  # the Gershgorin mass is rigorous: never heavier than it
        if c != 1.0:
            self.scale = c
            if self.block is not None:
                self.block[0].scale(c)
                self.block[1].scale(1.0 / c)
            else:
                self._inv_diag.scale(1.0 / c)
            self.diag.scale(c)

    def _lanczos_lambda_max(self, r: PETSc.Vec) -> Optional[float]:
        """Largest Ritz value of M⁻¹K (self-adjoint in the M inner product) after
        ``lanczos_steps`` Lanczos steps, K the tangent just assembled. The start vector is the
        sign pattern of the residual: zero on the Dirichlet rows (so their trivial modes stay
        out), rough (so the stiff modes are in it) and independent of the partition."""
        q = r.duplicate()
        q.setArray(np.sign(r.getArray(readonly=True)))
        q_prev, z, y, mz = q.duplicate(), q.duplicate(), q.duplicate(), q.duplicate()
        try:
            self.apply(q, mz)
            b0 = q.dot(mz)
            if not b0 > 0:
                return None
            q.scale(1.0 / math.sqrt(b0))
            alphas, betas = [], []
            beta = 0.0
            for j in range(self.options.lanczos_steps):
                self.K.mult(q, z)
                alpha = q.dot(z)
                self.apply_inverse(z, y)
                y.axpy(-alpha, q)
                if j:
                    y.axpy(-beta, q_prev)
                self.apply(y, mz)
                alphas.append(alpha)
                beta = math.sqrt(max(y.dot(mz), 0.0))
                if not math.isfinite(beta) or beta <= 1e-12 * abs(alpha):
                    break
                betas.append(beta)
                q_prev, q = q, q_prev
                y.copy(q)
                q.scale(1.0 / beta)
            n = len(alphas)
            T = np.diag(alphas) + np.diag(betas[: n - 1], 1) + np.diag(betas[: n - 1], -1)
            ritz = np.linalg.eigvalsh(T)
            lam = float(ritz[-1])
            self._ritz_min = float(ritz[0]) if ritz[0] > 0 else math.nan
            return lam if math.isfinite(lam) else None
        finally:
            for x in (q, q_prev, z, y, mz):
                x.destroy()

    def _assemble_rigorous(self, u: PETSc.Vec, bound: bool = True) -> None:
        """The mass of the rule; for "block" with bound=False the bare blocks (M = B)."""
        mass = self.options.mass
        if mass == "block":
            self._assemble_block(u, bound)
            self._inv_diag.set(0.0)  # not used: M⁻¹ is applied by blocks
            return
        if mass == "gershgorin":
            self._assemble_gershgorin(u)
        else:
            self._assemble_cfl(u)
        self._inv_diag.set(1.0)
        self._inv_diag.pointwiseDivide(self._inv_diag, self.diag)

    def _tangent_csr(self, u: PETSc.Vec):
        """The tangent at u, assembled into K; its local CSR arrays."""
        assemble_tangent(self.tangent, self.K, u)
        return self.K.getValuesCSR()

    def _assemble_block(self, u: PETSc.Vec, bound: bool) -> None:
        """block = (s B, (s B)⁻¹) with s from the ∞-norm bound, or s = 1 (the bare blocks,
        for the Lanczos scale) when not bound; diag = the diagonal of M."""
        m = self.diag
        ai, aj, av = self._tangent_csr(u)
        if len(ai) - 1 != m.getLocalSize() or len(self._block_ids) != m.getLocalSize():
            raise InputError("mass_blocks", "one block id per local dof of the vectors")
        if self.blocks is None or self.blocks.n != m.getLocalSize():
            self.blocks = BlockLayout(self._block_ids, m.getComm().tompi4py(),
                                      m.getOwnershipRange()[0])
        self._destroy_block()
        Bmat, Binv = self.blocks.matrices(ai, aj, av, m)
        if bound:  # s = safety (Δt²/4) ‖B⁻¹K‖_∞
            scale = self._bound_factor() * self._inf_norm(Binv)
            Bmat.scale(scale)
            Binv.scale(1.0 / scale)
        self.block = (Bmat, Binv)
        Bmat.getDiagonal(m)

    def _inf_norm(self, Binv: PETSc.Mat) -> float:
        """‖B⁻¹K‖_∞ over all ranks, 1 when it is 0 (a zero tangent: any scale is stable)."""
        C = Binv.matMult(self.K)
        ci, _, cv = C.getValuesCSR()
        sums = _abs_row_sums(ci, cv)
        C.destroy()
        norm = self.diag.getComm().tompi4py().allreduce(float(sums.max()) if len(sums) else 0.0,
                                                        op=MPI.MAX)
        return norm if norm > 0 else 1.0

    def _assemble_gershgorin(self, u: PETSc.Vec) -> None:
        m = self.diag
        ai, _, av = self._tangent_csr(u)
        if len(ai) - 1 != m.getLocalSize():
            raise InputError("tangent_matrix", "row layout equal to the vector layout")
        sums = _abs_row_sums(ai, av)
        arr = self._bound_factor() * sums
        m.setArray(arr)
        mmax = m.max()[1]  # collective: every rank calls it
        zero = sums <= 0.0
        if zero.any():
            arr[zero] = mmax if mmax > 0 else 1.0
            m.setArray(arr)

    def _assemble_cfl(self, u: PETSc.Vec) -> None:
        m = self.diag
        if callable(self.cfl_mass) and not isinstance(self.cfl_mass, PETSc.Vec):
            self.cfl_mass(u, m)
        else:
            self.cfl_mass.copy(m)
        if not m.min()[1] > 0:
            raise InputError("cfl_mass", "entries > 0")

    # -- lifetime --------------------------------------------------------------------------
    def _destroy_block(self) -> None:
        if self.block is not None:
            for mat in self.block:
                mat.destroy()
            self.block = None

    def close(self) -> None:
        """Destroy the mass vectors and matrices; the next solve builds them afresh."""
        self._destroy_block()
        for vec in (self.diag, self._inv_diag):
            if vec is not None:
                vec.destroy()
        self.diag = self._inv_diag = None
        self.ready = False
