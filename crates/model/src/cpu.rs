//! Zero-copy access to the f32 data of contiguous CPU tensors, for the fused inference loops that
//! replace chains of small candle operations.

use candle_core::{CpuStorage, Layout, Result, Storage, Tensor};

/// Whether `t` (and its graph) can take the fused CPU path: on the CPU and not tracked for gradients.
pub fn fusable(t: &Tensor) -> bool {
    t.device().is_cpu() && !t.track_op()
}

/// The f32 values of a CPU tensor in row-major order, borrowed from its storage when it is
/// contiguous (copied otherwise): what a custom operation's backward reads its tensors through.
pub enum F32Data<'a> {
    /// The tensor's storage (checked to be CPU f32) and the range of its values.
    Borrowed(
        Box<dyn std::ops::Deref<Target = Storage> + 'a>,
        usize,
        usize,
    ),
    /// A copy of a tensor that was not contiguous.
    Owned(Vec<f32>),
}

impl std::ops::Deref for F32Data<'_> {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        match self {
            F32Data::Borrowed(storage, start, end) => match &***storage {
                Storage::Cpu(CpuStorage::F32(v)) => &v[*start..*end],
                // f32_data checks the storage before it borrows it
                _ => &[],
            },
            F32Data::Owned(v) => v,
        }
    }
}

/// The f32 values of `t` without a copy where it is contiguous (see [`F32Data`]).
pub fn f32_data(t: &Tensor) -> Result<F32Data<'_>> {
    let (storage, layout) = t.storage_and_layout();
    if let (Storage::Cpu(CpuStorage::F32(_)), Some((start, end))) =
        (&*storage, layout.contiguous_offsets())
    {
        return Ok(F32Data::Borrowed(Box::new(storage), start, end));
    }
    drop(storage);
    Ok(F32Data::Owned(t.flatten_all()?.to_vec1()?))
}

/// The f32 values of a CPU storage with a contiguous layout (what a custom operation's `cpu_fwd`
/// is handed).
pub fn storage_f32<'a>(storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let Some((start, end)) = layout.contiguous_offsets() else {
        candle_core::bail!("the fused training operations need contiguous inputs")
    };
    Ok(&storage.as_slice::<f32>()?[start..end])
}

thread_local! {
    /// Whether training takes the fused operations of [`crate::gru_train`],
    /// [`crate::linear_bn_train`] and [`crate::decoder_train`] (on by default);
    /// [`with_candle_autograd`] turns them off on this thread.
    static ENABLED: std::cell::Cell<bool> = const { std::cell::Cell::new(true) };
}

/// Whether training on the CPU takes the fused operations on this thread.
pub fn enabled() -> bool {
    ENABLED.with(std::cell::Cell::get)
}

/// Run `f` with training built from candle's own operations on this thread (the reference the
/// fused backwards are tested against).
pub fn with_candle_autograd<R>(f: impl FnOnce() -> R) -> R {
    let before = ENABLED.with(|e| e.replace(false));
    let out = f();
    ENABLED.with(|e| e.set(before));
    out
}

/// Whether a training operation on `t` takes the fused CPU path: enabled, on the CPU, f32.
pub fn fused_training(t: &Tensor) -> bool {
    enabled() && t.device().is_cpu() && t.dtype() == candle_core::DType::F32
}
