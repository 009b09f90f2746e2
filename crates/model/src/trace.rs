//! Named intermediate tensors of a forward pass, for layer-by-layer comparison with the original
//! (the names are those of the parity fixtures' `chunk0_debug/*.npy`).

use std::collections::BTreeMap;

use candle_core::{Result, Tensor};

/// Intermediates by name.
pub type Trace = BTreeMap<String, Tensor>;

/// Store `value()` under `name` when a trace is being recorded (computed only then).
pub fn record(
    trace: &mut Option<&mut Trace>,
    name: &str,
    value: impl FnOnce() -> Result<Tensor>,
) -> Result<()> {
    if let Some(t) = trace.as_deref_mut() {
        t.insert(name.to_string(), value()?);
    }
    Ok(())
}
