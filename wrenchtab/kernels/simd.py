"""Explicit vector code where LLVM's auto-vectoriser, without fastmath, leaves scalar code.

``lane_sum8`` is a Numba intrinsic: its body is written in LLVM IR through llvmlite (Numba's own
code generator), as one 8-lane vector per step. Each lane does the same IEEE multiply and add,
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


@intrinsic
def lane_sum8(typingctx, values, base, corners, w_at, o_at, count):
    """(s_0 .. s_7) with s_r = sum over c < count, in order, of w_c * values[base + o_c + r],
    where w_c = corners[w_at + c] and o_c = corners[o_at + c].

    ``values`` a C-contiguous float64 or float32 array (float32 values are widened to float64
    before the product, exactly as ``w * float(v)``), ``corners`` a C-contiguous float64 array
    (the offsets o_c hold whole numbers, in values), the rest integers. Every values[base + o_c : ... + 8] must lie inside
    ``values``: the intrinsic does not check. Taking the corners as one array and two offsets,
    not as two slices, saves the caller two array views (and their reference counting).
    """
    sig = types.UniTuple(types.float64, LANES)(values, base, corners, w_at, o_at, count)
    single = values.dtype == types.float32  # float32 values are widened to float64, as a scalar loop does

    def codegen(context, builder, signature, args):
        vals, base_, crn, w_at_, o_at_, n = args
        data = context.make_array(signature.args[0])(context, builder, vals).data
        cd = context.make_array(signature.args[2])(context, builder, crn).data
        base64 = context.cast(builder, base_, signature.args[1], types.int64)
        wd = builder.gep(cd, [context.cast(builder, w_at_, signature.args[3], types.int64)])
        od = builder.gep(cd, [context.cast(builder, o_at_, signature.args[4], types.int64)])
        n64 = context.cast(builder, n, signature.args[5], types.int64)
        acc = cgutils.alloca_once_value(builder, ir.Constant(_V8, [0.0] * LANES))
        splat = ir.Constant(ir.VectorType(_I32, LANES), [0] * LANES)
        with cgutils.for_range(builder, n64) as loop:
            c = loop.index
            at = builder.add(base64, builder.fptosi(builder.load(builder.gep(od, [c])), _I64))
            if single:
                e = builder.load(builder.bitcast(builder.gep(data, [at]), _V8F.as_pointer()), align=4)
                e = builder.fpext(e, _V8)
            else:
                e = builder.load(builder.bitcast(builder.gep(data, [at]), _V8.as_pointer()), align=8)
            w = builder.insert_element(ir.Constant(_V8, ir.Undefined), builder.load(builder.gep(wd, [c])),
                                       ir.Constant(_I32, 0))
            w = builder.shuffle_vector(w, ir.Constant(_V8, ir.Undefined), splat)
            builder.store(builder.fadd(builder.load(acc), builder.fmul(w, e)), acc)
        v = builder.load(acc)
        return context.make_tuple(builder, signature.return_type,
                                  [builder.extract_element(v, ir.Constant(_I32, r)) for r in range(LANES)])

    return sig, codegen
