"""Explicit vector code where LLVM's auto-vectoriser, without fastmath, leaves scalar code.

``cell_sum8`` is a Numba intrinsic: its body is written in LLVM IR through llvmlite (Numba's own
code generator), as 8-lane vectors. Each lane does the same IEEE multiply and add,
in the same order, as the scalar loop it replaces, so the results are bit-identical to it (no
fused multiply-add, no reassociation: the jit policy in ``jit.py`` holds here too).
"""
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


LANES = 8

_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_V8 = ir.VectorType(ir.DoubleType(), LANES)
_V8F = ir.VectorType(ir.FloatType(), LANES)


POSITIONS = 8  # position corners one ``cell_sum8`` call combines


@intrinsic
def cell_sum8(typingctx, values, corners, p_at, w_at, o_at, count):
    """(r_0 .. r_7) with r_l = sum over p < POSITIONS, in order, of q_p * s_(p, l), where
    s_(p, l) = sum over c < count, in order, of w_c * values[b_p + o_c + l], all in one pass over
    the c (eight accumulators in registers): q_p = corners[p_at + p], b_p =
    corners[p_at + POSITIONS + p], w_c = corners[w_at + c], o_c = corners[o_at + c] (whole numbers
    stored as floats). Per lane and position the IEEE operations and their order are those of the
    scalar loops ``s += w_c * v`` and then ``r += q_p * s_p`` (an unused position has q_p = 0 and a
    valid base: it adds exact zeros). ``values`` float64 or float32 (widened), ``corners`` float64; nothing is
    checked.
    """
    sig = types.UniTuple(types.float64, LANES)(values, corners, p_at, w_at, o_at, count)
    single = values.dtype == types.float32

    def codegen(context, builder, signature, args):
        vals, crn, p_at_, w_at_, o_at_, n = args
        data = context.make_array(signature.args[0])(context, builder, vals).data
        cd = context.make_array(signature.args[1])(context, builder, crn).data
        pd = builder.gep(cd, [context.cast(builder, p_at_, signature.args[2], types.int64)])
        wd = builder.gep(cd, [context.cast(builder, w_at_, signature.args[3], types.int64)])
        od = builder.gep(cd, [context.cast(builder, o_at_, signature.args[4], types.int64)])
        n64 = context.cast(builder, n, signature.args[5], types.int64)
        splat = ir.Constant(ir.VectorType(_I32, LANES), [0] * LANES)
        zero = ir.Constant(_V8, [0.0] * LANES)

        def broadcast(x):
            v = builder.insert_element(ir.Constant(_V8, ir.Undefined), x, ir.Constant(_I32, 0))
            return builder.shuffle_vector(v, ir.Constant(_V8, ir.Undefined), splat)

        bases = [builder.fptosi(builder.load(builder.gep(pd, [ir.Constant(_I64, POSITIONS + p)])), _I64)
                 for p in range(POSITIONS)]
        accs = [cgutils.alloca_once_value(builder, zero) for _ in range(POSITIONS)]
        with cgutils.for_range(builder, n64) as loop:
            c = loop.index
            off = builder.fptosi(builder.load(builder.gep(od, [c])), _I64)
            w = broadcast(builder.load(builder.gep(wd, [c])))
            for p in range(POSITIONS):
                ptr = builder.gep(data, [builder.add(bases[p], off)])
                if single:
                    e = builder.fpext(builder.load(builder.bitcast(ptr, _V8F.as_pointer()), align=4), _V8)
                else:
                    e = builder.load(builder.bitcast(ptr, _V8.as_pointer()), align=8)
                builder.store(builder.fadd(builder.load(accs[p]), builder.fmul(w, e)), accs[p])
        r = zero
        for p in range(POSITIONS):
            q = broadcast(builder.load(builder.gep(pd, [ir.Constant(_I64, p)])))
            r = builder.fadd(r, builder.fmul(q, builder.load(accs[p])))
        return context.make_tuple(builder, signature.return_type,
                                  [builder.extract_element(r, ir.Constant(_I32, l)) for l in range(LANES)])

    return sig, codegen
