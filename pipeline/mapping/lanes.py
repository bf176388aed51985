"""Four rays at a time: the integration's free-space walk (kernels.py) stepped in AVX2-width vector lanes.

Why: the scalar 3D DDA spends much of its time on mispredicted branches, because which axis steps next is
random from step to step. Here four rays step together in SIMD registers, with compares and masks instead
of branches, until all four have stopped, so their state never leaves the registers. numba has no vector
types, so the loop is LLVM IR written with llvmlite (numba's own code generator) as an `@intrinsic`: no
compiler or extension module beyond numba. Measured on the benchmark clouds (AMD EPYC, 1 thread, the same
rays): the walk 1.3-1.5x faster than the scalar one ray at a time with its box-entry jump. The castRay
kernel stays scalar: its lanes (state gathers, rays that stop at very different lengths) were 1.5x slower.

Exactness: every lane computes what the scalar reference `_walk_free_stepwise` computes, operation for
operation, in IEEE double: per step x steps iff tx < ty and tx < tz, y iff not tx < ty and ty < tz, z
otherwise (the scalar branch order, hence the same tie-breaking at voxel edges and corners); the stepped
axis adds its tDelta and the others add +0.0 (a select there is compiled into a masked store, slow and
blocking store forwarding; t + 0.0 == t, and -0.0 becoming +0.0 changes no comparison or later sum). The
rest is integer arithmetic. A stopped lane is frozen (no axis steps) and stores into a scratch byte instead
of the grid. Masks are 64-bit rows (0 or -1): i1 vectors cost pack/unpack instructions on x86.

Layout: the rays of a block are set up by scalar code (kernels._walk_setup) in rows, one row per quantity
and one column per ray, so four consecutive rays load as one vector per quantity:
  SF float64: tx ty tz ddx ddy ddz length
  SI int64:   v ix iy iz vx vy vz sx sy sz iex iey iez inside alive
where v is the flat index (ix * ny + iy) * nz + iz (linear, so it is carried along outside the grid too),
vx = sx * ny * nz, vy = sy * nz, vz = sz, (iex, iey, iez) the end voxel and inside/alive masks.
"""
from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

LANES = 4
_F64 = ir.DoubleType()
_I64 = ir.IntType(64)
_I32 = ir.IntType(32)
_I8 = ir.IntType(8)
_VD = ir.VectorType(_F64, LANES)
_VI = ir.VectorType(_I64, LANES)

WALK_SF, WALK_SI = 7, 15


class _Lanes:
    """Small helpers over an llvmlite IRBuilder for four-lane vectors."""

    def __init__(self, builder: ir.IRBuilder) -> None:
        self.b = builder
        self.ones = ir.Constant(_VI, [-1] * LANES)

    def splat(self, x, vtype=_VI):
        v = ir.Constant(vtype, ir.Undefined)
        for lane in range(LANES):
            v = self.b.insert_element(v, x, ir.Constant(_I32, lane))
        return v

    def rows(self, array, first: int, count: int, k, vtype):
        """(addresses, values) of rows first .. first + count - 1 of a C-order (rows, n) array at columns
        k .. k + 3."""
        b = self.b
        ncol = b.extract_value(array.shape, 1)
        addrs, vals = [], []
        for r in range(first, first + count):
            off = b.add(b.mul(ir.Constant(_I64, r), ncol), k)
            p = b.bitcast(b.gep(array.data, [off], inbounds=True), vtype.as_pointer())
            addrs.append(p)
            vals.append(b.load(p, align=8))
        return addrs, vals

    def wide(self, m):
        """An i1 vector as a 0 / -1 int64 row."""
        return self.b.sext(m, _VI)

    def all3(self, op, a, c):
        """i1 vector: the signed comparison `op` holds on all three axes."""
        b = self.b
        return b.and_(b.and_(b.icmp_signed(op, a[0], c[0]), b.icmp_signed(op, a[1], c[1])),
                      b.icmp_signed(op, a[2], c[2]))

    def min3(self, t):
        b = self.b
        m = b.select(b.fcmp_ordered("<", t[1], t[2]), t[1], t[2])
        return b.select(b.fcmp_ordered("<", t[0], m), t[0], m)

    def dda_step(self, alive, t, d, idx, steps, v, vsteps):
        """One DDA step of the live lanes (`alive`: a 0 / -1 row), with the scalar walks' comparisons;
        returns (t, idx, v). Masks stay 64-bit rows (no i1 vectors: those cost pack/unpack instructions)."""
        b = self.b
        a = self.wide(b.fcmp_ordered("<", t[0], t[1]))
        cx = b.and_(a, self.wide(b.fcmp_ordered("<", t[0], t[2])))
        cy = b.and_(b.xor(a, self.ones), self.wide(b.fcmp_ordered("<", t[1], t[2])))
        cz = b.xor(b.or_(cx, cy), self.ones)
        c = [b.and_(cx, alive), b.and_(cy, alive), b.and_(cz, alive)]
        t = [b.fadd(t[q], b.bitcast(b.and_(b.bitcast(d[q], _VI), c[q]), _VD)) for q in range(3)]
        idx = [b.add(idx[q], b.and_(steps[q], c[q])) for q in range(3)]
        dv = b.or_(b.or_(b.and_(vsteps[0], c[0]), b.and_(vsteps[1], c[1])), b.and_(vsteps[2], c[2]))
        return t, idx, b.add(v, dv)

    def lane_addresses(self, use, base, v, other):
        """Per lane: the address base + v where `use` (a 0 / -1 row), else `other` (a scalar address)."""
        b = self.b
        addr = b.or_(b.and_(use, b.add(self.splat(base), v)), b.and_(b.xor(use, self.ones), self.splat(other)))
        return [b.inttoptr(b.extract_element(addr, ir.Constant(_I32, lane)), _I8.as_pointer())
                for lane in range(LANES)]

    def loop(self, name: str, init: list):
        """Open a loop whose carried values start at `init`; returns (phis, close) where close(values, exit)
        feeds the next iteration's values and leaves the loop when the i1 `exit` is true."""
        b = self.b
        pre = b.block
        body = b.append_basic_block(name + ".loop")
        after = b.append_basic_block(name + ".out")
        b.branch(body)
        b.position_at_end(body)
        phis = []
        for x in init:
            p = b.phi(x.type)
            p.add_incoming(x, pre)
            phis.append(p)

        def close(values, exit_):
            for p, x in zip(phis, values):
                p.add_incoming(x, b.block)
            b.cbranch(exit_, after, body)
            b.position_at_end(after)
        return phis, close

    def none_alive(self, alive):
        """i1: no lane of the 0 / -1 row `alive` is set."""
        b = self.b
        x = b.or_(b.extract_element(alive, ir.Constant(_I32, 0)), b.extract_element(alive, ir.Constant(_I32, 1)))
        y = b.or_(b.extract_element(alive, ir.Constant(_I32, 2)), b.extract_element(alive, ir.Constant(_I32, 3)))
        return b.icmp_signed("==", b.or_(x, y), ir.Constant(_I64, 0))


@intrinsic
def walk_group4(typingctx, sf, si, k, shape, free, scratch):
    """Walk rays k .. k + 3 of a set-up block (rows above) like `_walk_free_stepwise` after its start voxel:
    per step, a lane stops at its end voxel, when its next crossing lies beyond its length, or when it leaves
    the grid after having been inside; otherwise, in the grid, it marks free[v] = 1. Returns when every lane
    has stopped (int64 0)."""
    sig = types.int64(sf, si, types.int64, shape, free, scratch)

    def codegen(context, builder, signature, args):
        L = _Lanes(builder)
        b = builder
        sfa, sia, sha, fra, sca = (context.make_array(signature.args[q])(context, builder, args[q])
                                   for q in (0, 1, 3, 4, 5))
        k = args[2]
        _, f = L.rows(sfa, 0, WALK_SF, k, _VD)
        _, i = L.rows(sia, 0, WALK_SI, k, _VI)
        # Grid indices are carried biased by -2**63 (x + 2**63 wraps to x ^ 2**63), so that "0 <= i < n", an
        # unsigned compare AVX2 does not have, is one signed compare of the biased values.
        bias = ir.Constant(_VI, [-(1 << 63)] * LANES)
        n = [b.add(L.splat(b.load(b.gep(sha.data, [ir.Constant(_I64, q)]))), bias) for q in range(3)]
        free_base = b.ptrtoint(fra.data, _I64)
        scratch = b.ptrtoint(sca.data, _I64)
        d, length, vsteps, steps = f[3:6], f[6], i[4:7], i[7:10]
        end = [b.add(e, bias) for e in i[10:13]]
        (tx, ty, tz, ix, iy, iz, v, inside, alive), close = L.loop(
            "walk4", f[0:3] + [b.add(x, bias) for x in i[1:4]] + [i[0], i[13], i[14]])
        t, idx, v = L.dda_step(alive, [tx, ty, tz], d, [ix, iy, iz], steps, v, vsteps)
        ins = L.wide(L.all3("<", idx, n))
        stop = b.or_(b.or_(L.wide(L.all3("==", idx, end)), L.wide(b.fcmp_ordered(">", L.min3(t), length))),
                     b.and_(inside, b.xor(ins, L.ones)))
        go = b.and_(alive, b.xor(stop, L.ones))
        mark = b.and_(ins, go)
        for p in L.lane_addresses(mark, free_base, v, scratch):
            b.store(ir.Constant(_I8, 1), p)
        close(t + idx + [v, b.or_(inside, mark), go], L.none_alive(go))
        return ir.Constant(_I64, 0)
    return sig, codegen


def _vector_intrinsic(builder, name, x):
    """Call the LLVM intrinsic `name` (llvm.sqrt, llvm.floor, llvm.fabs) on a <4 x double>."""
    fnty = ir.FunctionType(_VD, [_VD])
    fn = builder.module.globals.get(name + ".v4f64") or ir.Function(builder.module, fnty, name + ".v4f64")
    return builder.call(fn, [x])


@intrinsic
def walk_setup4(typingctx, ends, j, last, frame, frame_keys, sf, si, c):
    """Set up rays j .. j + 3 (rows of `ends`, float32 (n, 3) C-order; rows past `last` repeat it) from one
    origin into columns c .. c + 3 of the lane rows, as kernels._ray_setup (computeRayKeys' float_border
    variant) and _walk_setup compute them, in four lanes:
      d = float(e - o), |d| = sqrt(double(float(float(dx^2 + dy^2) + dz^2))), u = double(float(d / float|d|));
      per axis step = sign(u), tMax = (border - o) / u and tDelta = res / |u| where it moves (else DBL_MAX),
      border = (k + 0.5) res + double(float(step res 0.5)); end key floor(res_factor * double(e)) - kmin.
    A lane is alive iff |d| > 0 and its start voxel is not its end voxel.
    frame float64: ox oy oz res res_factor (the origin's float32 values); frame_keys int64: origin keys
    kx ky kz, start indices ix iy iz, start flat index v, inside (0/-1), kmin x y z, ny, nz."""
    sig = types.int64(ends, types.int64, types.int64, frame, frame_keys, sf, si, types.int64)

    def codegen(context, builder, signature, args):
        L = _Lanes(builder)
        b = builder
        ea, fa, ka, sfa, sia = (context.make_array(signature.args[q])(context, builder, args[q])
                                for q in (0, 3, 4, 5, 6))
        j, n_last, c = args[1], args[2], args[7]
        _f32t = ir.FloatType()
        vf = ir.VectorType(_f32t, LANES)

        def scalar(arr, q):
            return b.load(b.gep(arr.data, [ir.Constant(_I64, q)]))
        fr = [scalar(fa, q) for q in range(5)]
        kr = [scalar(ka, q) for q in range(13)]
        e = [ir.Constant(vf, ir.Undefined) for _ in range(3)]
        for lane in range(LANES):
            row = b.add(j, ir.Constant(_I64, lane))
            row = b.select(b.icmp_signed(">", row, n_last), n_last, row)
            for a in range(3):
                x = b.load(b.gep(ea.data, [b.add(b.mul(row, ir.Constant(_I64, 3)), ir.Constant(_I64, a))]))
                e[a] = b.insert_element(e[a], x, ir.Constant(_I32, lane))
        o32 = [L.splat(b.fptrunc(fr[a], _f32t), vf) for a in range(3)]
        res, res_factor = fr[3], fr[4]
        d = [b.fsub(e[a], o32[a]) for a in range(3)]
        sq = b.fadd(b.fadd(b.fmul(d[0], d[0]), b.fmul(d[1], d[1])), b.fmul(d[2], d[2]))
        ln = _vector_intrinsic(b, "llvm.sqrt", b.fpext(sq, _VD))
        fl = b.fptrunc(ln, vf)
        zero_d = ir.Constant(_VD, [0.0] * LANES)
        big = ir.Constant(_VD, [1.7976931348623157e308] * LANES)
        half = ir.Constant(_F64, 0.5)
        steps, tmax, tdelta, iend = [], [], [], []
        for a in range(3):
            u = b.fpext(b.fdiv(d[a], fl), _VD)
            pos = b.fcmp_ordered(">", u, zero_d)
            neg = b.fcmp_ordered("<", u, zero_d)
            step = b.sub(b.zext(pos, _VI), b.zext(neg, _VI))
            base = b.fmul(b.fadd(b.sitofp(kr[a], _F64), half), res)
            shift = b.fpext(b.fptrunc(b.fmul(b.fmul(b.sitofp(step, _VD), L.splat(res, _VD)),
                                             L.splat(half, _VD)), vf), _VD)
            border = b.fadd(L.splat(base, _VD), shift)
            moving = b.or_(pos, neg)
            tmax.append(b.select(moving, b.fdiv(b.fsub(border, L.splat(fr[a], _VD)), u), big))
            tdelta.append(b.select(moving, b.fdiv(L.splat(res, _VD), _vector_intrinsic(b, "llvm.fabs", u)), big))
            steps.append(step)
            key = b.fptosi(_vector_intrinsic(b, "llvm.floor", b.fmul(L.splat(res_factor, _VD), b.fpext(e[a], _VD))),
                           _VI)
            iend.append(b.sub(key, L.splat(kr[8 + a])))
        start = [L.splat(kr[3 + a]) for a in range(3)]
        go = b.and_(b.fcmp_ordered(">", ln, zero_d), b.not_(L.all3("==", iend, start)))
        ny_nz = b.mul(kr[11], kr[12])
        sfaddr, _ = L.rows(sfa, 0, WALK_SF, c, _VD)
        siaddr, _ = L.rows(sia, 0, WALK_SI, c, _VI)
        fvals = tmax + tdelta + [b.select(go, b.fpext(fl, _VD), ir.Constant(_VD, [-1.0] * LANES))]
        ivals = ([L.splat(kr[6])] + start + [b.mul(steps[0], L.splat(ny_nz)), b.mul(steps[1], L.splat(kr[12])),
                                              steps[2]] + steps + iend + [L.splat(kr[7]), L.wide(go)])
        for p, x in zip(sfaddr, fvals):
            b.store(x, p, align=8)
        for p, x in zip(siaddr, ivals):
            b.store(x, p, align=8)
        return ir.Constant(_I64, 0)
    return sig, codegen
