//! Zero-copy access to the f32 data of contiguous CPU tensors, for the fused inference loops that
//! replace chains of small candle operations.

use candle_core::{Result, Storage, Tensor};

/// Whether `t` (and its graph) can take the fused CPU path: on the CPU and not tracked for gradients.
pub fn fusable(t: &Tensor) -> bool {
    t.device().is_cpu() && !t.track_op()
}

/// Run `f` on the f32 values of `t` in row-major order (made contiguous first if needed).
pub fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        candle_core::bail!("fused path needs a CPU tensor")
    };
    let Some((start, end)) = layout.contiguous_offsets() else {
        candle_core::bail!("tensor is not contiguous")
    };
    Ok(f(&cpu.as_slice::<f32>()?[start..end]))
}
