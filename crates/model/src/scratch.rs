//! Buffers the fused training operations reuse from one call to the next.
//!
//! A training step allocates and frees the same large work buffers every time (the gates, input
//! projections and gate gradients of the GRUs, the normalised activations of the highway: some
//! 600 MB per seq2seq-context step). `vec![0.0; n]` zeroes each of them, and the zeroing of memory
//! the allocator hands back (glibc zeroes a reused block for `calloc`) was ≈ 6 % of a step. The
//! operations take their work buffers from here and give them back when they are done; a buffer
//! taken holds whatever values its last user left, so only buffers whose every value is written
//! before it is read come from here.

use std::sync::Mutex;

/// The buffers given back and not yet taken again.
static POOL: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

/// At most this many buffers are kept; a buffer given back beyond that is freed.
const MAX_BUFFERS: usize = 256;

/// At most this many f32 values are kept in all (2 GiB): more than one step of the context models
/// uses at once.
const MAX_VALUES: usize = 512 << 20;

/// A buffer of `len` values, which are **unspecified** (what an earlier user left, or zeros): the
/// caller writes every value before it reads it. The smallest kept buffer that is large enough,
/// or a new one.
pub(crate) fn take(len: usize) -> Vec<f32> {
    let found = {
        let mut pool = POOL.lock().unwrap_or_else(|e| e.into_inner());
        let best = pool
            .iter()
            .enumerate()
            .filter(|(_, b)| b.capacity() >= len)
            .min_by_key(|(_, b)| b.capacity())
            .map(|(k, _)| k);
        best.map(|k| pool.swap_remove(k))
    };
    match found {
        Some(mut buffer) => {
            // within the capacity: no reallocation, and only values past the old length are zeroed
            buffer.resize(len, 0.0);
            buffer
        }
        None => vec![0.0; len],
    }
}

/// Give a buffer back for a later [`take`].
pub(crate) fn give(buffer: Vec<f32>) {
    if buffer.capacity() == 0 {
        return;
    }
    let mut pool = POOL.lock().unwrap_or_else(|e| e.into_inner());
    let kept: usize = pool.iter().map(Vec::capacity).sum();
    if pool.len() < MAX_BUFFERS && kept + buffer.capacity() <= MAX_VALUES {
        pool.push(buffer);
    }
}

#[cfg(test)]
mod tests {
    use super::{give, take};

    #[test]
    fn a_buffer_given_back_is_taken_again_with_the_length_asked_for() {
        let mut a = take(1000);
        assert_eq!(a.len(), 1000);
        a.fill(7.0);
        let ptr = a.as_ptr();
        give(a);
        // the pool is shared by the tests of this process: look for the buffer among a few takes
        let mut taken = Vec::new();
        let mut found = false;
        for _ in 0..300 {
            let b = take(600);
            assert_eq!(b.len(), 600);
            found |= b.as_ptr() == ptr;
            taken.push(b);
            if found {
                break;
            }
        }
        assert!(found, "the buffer given back was not reused");
        for b in taken {
            give(b);
        }
    }
}
