/* AllTypes: every output is its input (direct feedthrough) or parameter, unchanged. */
#include <string.h>

#include "model.h"

static void outputs(ModelData *d) {
    int i;
    d->f32[F32_Float32_out] = d->f32[F32_Float32_in];
    d->f64[F_Float64_out] = d->f64[F_Float64_in];
    d->i8[I8_Int8_out] = d->i8[I8_Int8_in];
    d->u8[U8_UInt8_out] = d->u8[U8_UInt8_in];
    d->i16[I16_Int16_out] = d->i16[I16_Int16_in];
    d->u16[U16_UInt16_out] = d->u16[U16_UInt16_in];
    d->i32[I_Int32_out] = d->i32[I_Int32_in];
    d->u32[U32_UInt32_out] = d->u32[U32_UInt32_in];
    d->i64[I64_Int64_out] = d->i64[I64_Int64_in];
    d->u64[U64_UInt64_out] = d->u64[U64_UInt64_in];
    d->b[B_Boolean_out] = d->b[B_Boolean_in];
    d->enm[E_Enumeration_out] = d->enm[E_Enumeration_in];
    memcpy(d->str[S_label_out], d->str[S_label], FLX_STRING_MAX);
    memcpy(FLX_BINARY(d, blob_out), FLX_BINARY(d, blob), FLX_BINARY_SIZE(d, blob));
    FLX_BINARY_SIZE(d, blob_out) = FLX_BINARY_SIZE(d, blob);
    for (i = 0; i < 3; i++) d->f64[F_vec_out + i] = d->f64[F_vec_in + i];
    for (i = 0; i < 6; i++) d->f64[F_mat_out + i] = d->f64[F_mat + i];
}

ModelStatus model_initialize(ModelInstance *inst) {
    outputs(flx_data(inst));
    return MODEL_OK;
}

ModelStatus model_do_step(ModelInstance *inst, double h) {
    (void)h;
    outputs(flx_data(inst));
    return MODEL_OK;
}

ModelStatus model_update_outputs(ModelInstance *inst) {
    outputs(flx_data(inst));
    return MODEL_OK;
}

void model_free(ModelInstance *inst) { (void)inst; }
