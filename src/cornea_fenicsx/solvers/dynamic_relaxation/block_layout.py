"""The blocks of a block-diagonal fictitious mass on a distributed layout, and their dense
algebra (gather, invert, scatter back as AIJ matrices)."""

from __future__ import annotations

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from ...errors import InputError


def check_block_ids(block_ids) -> np.ndarray:
    ids = np.asarray(block_ids)
    if ids.ndim != 1 or (len(ids) and (not np.issubdtype(ids.dtype, np.integer) or ids.min() < 0)):
        raise InputError("mass_blocks", "a 1-D array of block ids >= 0, one per local dof")
    return ids.astype(np.int64)


class BlockLayout:
    """The blocks of mass="block" on a distributed layout, and their dense algebra.

    Block ids are global: the dofs of one id form one block even when they are owned by
    several ranks (a node column cut by the partition). Every block has a home rank (its only
    rank, or the lowest one for a split block) that gathers the block's tangent entries from
    the owners of its rows, inverts it, and sends each owner its rows of B and B⁻¹. B and B⁻¹
    are then AIJ Mats on the vectors' layout; the rows of a split block have off-process
    columns, which PETSc's MatMult handles. A split block is rare and small, so the messages
    are too.
    """

    def __init__(self, ids: np.ndarray, comm, row_start: int):
        self.n, self.comm, self.row_start = len(ids), comm, row_start
        gidx = row_start + np.arange(self.n, dtype=np.int64)
        rank, size = comm.rank, comm.size
        # blocks present on several ranks, and their home (the lowest of them)
        mine = np.unique(ids)
        if size > 1:
            every = comm.allgather(mine)
            cat = np.concatenate(every)
            who = np.concatenate([np.full(len(a), r) for r, a in enumerate(every)])
            keys, first, counts = np.unique(cat, return_index=True, return_counts=True)
            split_keys, split_home = keys[counts > 1], who[first[counts > 1]]
        else:
            split_keys = split_home = np.zeros(0, dtype=np.int64)
        local_split = np.isin(ids, split_keys)
        # the member table: (block id, global dof) of my blocks and of every split block
        if size > 1:
            parts = comm.allgather((ids[local_split], gidx[local_split]))
            s_keys = np.concatenate([p[0] for p in parts]).astype(np.int64)
            s_gidx = np.concatenate([p[1] for p in parts]).astype(np.int64)
        else:
            s_keys = s_gidx = np.zeros(0, dtype=np.int64)
        t_keys = np.concatenate([ids[~local_split], s_keys])
        t_gidx = np.concatenate([gidx[~local_split], s_gidx])
        order = np.lexsort((t_gidx, t_keys))
        t_keys, t_gidx = t_keys[order], t_gidx[order]
        self._nglob = int(comm.allreduce(int(gidx.max()) + 1 if self.n else 0, op=MPI.MAX))
        self._codes = t_keys * self._nglob + t_gidx         # sorted (key-major)
        tb_keys, tb_start, tb_size = np.unique(t_keys, return_index=True, return_counts=True)
        self.tb_keys, self.tb_start, self.tb_size = tb_keys, tb_start, tb_size
        t_block = np.repeat(np.arange(len(tb_keys)), tb_size)
        self.t_block, self.t_pos, self.t_gidx = t_block, np.arange(len(t_keys)) - tb_start[t_block], t_gidx
        home = np.full(len(tb_keys), rank)
        is_split = np.zeros(len(tb_keys), dtype=bool)
        if len(split_keys):
            where = np.minimum(np.searchsorted(split_keys, tb_keys), len(split_keys) - 1)
            is_split = split_keys[where] == tb_keys
            home[is_split] = split_home[where[is_split]]
        self.tb_home, self.tb_split = home, is_split
        # the blocks I invert (home == me), padded to the largest size
        self.homed = np.nonzero(home == rank)[0]
        self.size = int(tb_size[self.homed].max()) if len(self.homed) else 1
        self.h_index = np.full(len(tb_keys), -1)
        self.h_index[self.homed] = np.arange(len(self.homed))
        # my rows: table entry, block, position
        t_of_row = np.searchsorted(self._codes, ids * self._nglob + gidx)
        self.row_block, self.row_pos = t_block[t_of_row], self.t_pos[t_of_row]
        self.row_size = tb_size[self.row_block]
        self.width = max(self.size, int(self.row_size.max()) if self.n else 1)
        # CSR columns of B and B⁻¹: the global dofs of each row's block
        total = int(self.row_size.sum())
        first = np.repeat(tb_start[self.row_block], self.row_size)
        offset = np.arange(total) - np.repeat(np.cumsum(self.row_size) - self.row_size, self.row_size)
        self._indptr = np.concatenate([[0], np.cumsum(self.row_size)]).astype(PETSc.IntType)
        self._cols = t_gidx[first + offset].astype(PETSc.IntType)
        self._ranges = np.array(comm.allgather(row_start)) if size > 1 else np.array([row_start])
        self._cache = None

    def _pattern(self, ai, aj):
        c = self._cache
        if c is not None and np.array_equal(c["ai"], ai) and np.array_equal(c["aj"], aj):
            return c
        rows = np.repeat(np.arange(self.n), np.diff(ai))
        cols = np.asarray(aj, dtype=np.int64)
        code = self.tb_keys[self.row_block[rows]] * self._nglob + cols
        t = np.minimum(np.searchsorted(self._codes, code), max(len(self._codes) - 1, 0))
        inblock = np.nonzero(self._codes[t] == code)[0] if len(self._codes) else np.zeros(0, int)
        blk = self.row_block[rows[inblock]]
        c = {"ai": np.array(ai), "aj": np.array(aj), "rows": rows, "inblock": inblock,
             "blk": blk, "pr": self.row_pos[rows[inblock]], "pc": self.t_pos[t[inblock]]}
        self._cache = c
        return c

    def matrices(self, ai, aj, av, like: PETSc.Vec):
        """B = blockdiag(K_II) and B⁻¹ as AIJ Mats on the layout of `like`, from the local CSR
        rows (ai, aj, av; global columns) of the tangent. A block that is not positive definite
        becomes its Gershgorin diagonal (row sums of |K|; 1 for an empty row)."""
        B, D = self._homed_blocks(ai, aj, av)
        valid = np.arange(self.size)[None, :] < self.tb_size[self.homed][:, None]
        pb, ps = np.nonzero(~valid)
        B[pb, ps, ps] = 1.0
        _diagonal_where_indefinite(B, D, valid)
        Binv = np.linalg.inv(B) if len(self.homed) else B.copy()
        row_B, row_Bi = self._my_rows(B, Binv)
        keep = np.arange(self.width)[None, :] < self.row_size[:, None]
        n, N = like.getSizes()
        mats = []
        for values in (row_B[keep], row_Bi[keep]):
            mat = PETSc.Mat().createAIJ(size=((n, N), (n, N)), comm=like.getComm(),
                                        csr=(self._indptr, self._cols, values))
            mat.assemble()
            mats.append(mat)
        return mats[0], mats[1]

    def _homed_blocks(self, ai, aj, av):
        """(B, D): the dense blocks this rank inverts, padded to `size`, and their rows' sums of
        |K| (for the fallback); entries of blocks homed elsewhere are sent to their home."""
        comm, rank, size, s = self.comm, self.comm.rank, self.comm.size, self.size
        pat = self._pattern(ai, aj)
        vals = np.asarray(av, dtype=float)
        absrow = np.bincount(pat["rows"], weights=np.abs(vals), minlength=self.n)
        blk, pr, pc, ev = pat["blk"], pat["pr"], pat["pc"], vals[pat["inblock"]]
        rb, rp = self.row_block, self.row_pos
        got = []
        if size > 1:
            away = self.tb_home[blk] != rank
            away_rows = self.tb_home[rb] != rank
            out = [None] * size
            for q in np.unique(np.concatenate([self.tb_home[blk[away]], self.tb_home[rb[away_rows]]])):
                e = away & (self.tb_home[blk] == q)
                r = away_rows & (self.tb_home[rb] == q)
                out[q] = (self.tb_keys[blk[e]], pr[e], pc[e], ev[e],
                          self.tb_keys[rb[r]], rp[r], absrow[r])
            got = comm.alltoall(out)
        nh = len(self.homed)
        B = np.zeros((nh, s, s))
        D = np.zeros((nh, s))
        mine = self.tb_home[blk] == rank
        B[self.h_index[blk[mine]], pr[mine], pc[mine]] = ev[mine]
        mrow = self.tb_home[rb] == rank
        D[self.h_index[rb[mrow]], rp[mrow]] = absrow[mrow]
        for msg in got:
            if msg is None:
                continue
            k, a, b, v, kr, ar, dr = msg
            hb = self.h_index[np.searchsorted(self.tb_keys, k)]
            B[hb, a, b] = v
            D[self.h_index[np.searchsorted(self.tb_keys, kr)], ar] = dr
        return B, D

    def _my_rows(self, B, Binv):
        """This rank's rows of B and B⁻¹ (width `width`): from its homed blocks, or sent back by
        the home of a split block."""
        rank, s, w = self.comm.rank, self.size, self.width
        rb, rp = self.row_block, self.row_pos
        row_B = np.zeros((self.n, w))
        row_Bi = np.zeros((self.n, w))
        here = self.tb_home[rb] == rank
        row_B[here, :s] = B[self.h_index[rb[here]], rp[here]]
        row_Bi[here, :s] = Binv[self.h_index[rb[here]], rp[here]]
        if self.comm.size == 1:
            return row_B, row_Bi
        back = [None] * self.comm.size
        hs = self.homed[self.tb_split[self.homed]]  # my homed split blocks
        if len(hs):
            t = np.concatenate([self.tb_start[b] + np.arange(self.tb_size[b]) for b in hs])
            owner = np.searchsorted(self._ranges, self.t_gidx[t], side="right") - 1
            for q in np.unique(owner):
                if q != rank:
                    sel = t[owner == q]
                    hb = self.h_index[self.t_block[sel]]
                    back[q] = (self.t_gidx[sel], B[hb, self.t_pos[sel]], Binv[hb, self.t_pos[sel]])
        for msg in self.comm.alltoall(back):
            if msg is not None:
                g, rB, rBi = msg
                loc = g - self.row_start
                k = min(w, rB.shape[1])
                row_B[loc, :k] = rB[:, :k]
                row_Bi[loc, :k] = rBi[:, :k]
        return row_B, row_Bi


def _diagonal_where_indefinite(B, D, valid) -> None:
    """Replace (in place) each block that is not positive definite by its Gershgorin diagonal."""
    if not len(B):
        return
    s = B.shape[1]
    sym = 0.5 * (B + B.transpose(0, 2, 1))
    ok = np.linalg.eigvalsh(sym)[:, 0] > 1e-12 * np.abs(sym).max(axis=(1, 2))
    if not ok.all():
        bad = np.nonzero(~ok)[0]
        d = np.where(valid[bad], D[bad], 1.0)
        d[d <= 0.0] = 1.0
        B[bad] = 0.0
        B[bad[:, None], np.arange(s)[None, :], np.arange(s)[None, :]] = d
