//! FineMotion's training loss `custom_loss` (spec §7.2): L1 + α·velocity-L1 − β·time-L2, and the
//! `BCEWithLogitsLoss` of the adversarial training (spec §7.3).

use candle_core::{Result, Tensor};

/// The original's `--alpha` default (weight of the velocity term).
pub const DEFAULT_ALPHA: f64 = 0.01;
/// The original's `--beta` default (weight of the time-L2 reward).
pub const DEFAULT_BETA: f64 = 1.0;

/// `custom_loss(o, t)` for time-major predictions and targets (T, B, 45), n = T·B·45:
/// mean |o − t| + α·Σ_{k≥1} |o_k − o_{k−1}| / n − β·Σ_{b,d} ‖o[·, b, d]‖₂ / n.
///
/// spec §7.2: the third term is the L2 norm *over time* of the raw output (not a variance), so it
/// rewards large outputs; the code comment in the original says "MSE" but the first term is L1.
pub fn custom_loss(output: &Tensor, target: &Tensor, alpha: f64, beta: f64) -> Result<Tensor> {
    let (t_len, _, _) = output.dims3()?;
    if t_len < 2 {
        candle_core::bail!("the loss needs at least two time steps, got {t_len}");
    }
    let n = output.elem_count() as f64;
    let rec = (output - target)?.abs()?.mean_all()?;
    let velocity = (output.narrow(0, 1, t_len - 1)? - output.narrow(0, 0, t_len - 1)?)?
        .abs()?
        .sum_all()?;
    let time_l2 = output.sqr()?.sum(0)?.sqrt()?.sum_all()?;
    (rec + (velocity * (alpha / n))?)? - (time_l2 * (beta / n))?
}

/// A term the original does not have: the L1 distance between the output's and the target's
/// frame-to-frame velocities, Σ_{k≥1} |(o_k − o_{k−1}) − (t_k − t_{k−1})| / n for time-major (T, B,
/// 45) tensors, n = T·B·45. Unlike the velocity term of [`custom_loss`], which penalises all output
/// motion, it penalises only motion the target does not make (and the lack of motion it makes):
/// moving while the target holds still costs as much as holding still while it moves.
pub fn velocity_match_loss(output: &Tensor, target: &Tensor) -> Result<Tensor> {
    let (t_len, _, _) = output.dims3()?;
    if t_len < 2 {
        candle_core::bail!("the loss needs at least two time steps, got {t_len}");
    }
    let n = output.elem_count() as f64;
    let velocity = |x: &Tensor| x.narrow(0, 1, t_len - 1)? - x.narrow(0, 0, t_len - 1)?;
    (velocity(output)? - velocity(target)?)?
        .abs()?
        .sum_all()?
        .affine(1.0 / n, 0.0)
}

/// `torch.nn.BCEWithLogitsLoss()(logits, full_like(logits, target))`: the mean over all elements
/// of −[y·log σ(x) + (1 − y)·log(1 − σ(x))], in PyTorch's overflow-free form
/// (1 − y)·x + m + log(e^(−m) + e^(−x−m)) with m = max(−x, 0).
pub fn bce_with_logits(logits: &Tensor, target: f64) -> Result<Tensor> {
    let m = logits.neg()?.relu()?;
    let log_term = (m.neg()?.exp()? + (logits.neg()? - &m)?.exp()?)?.log()?;
    ((logits * (1.0 - target))? + m)?.add(&log_term)?.mean_all()
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Tensor};

    use super::{bce_with_logits, custom_loss, velocity_match_loss};

    #[test]
    fn bce_with_logits_equals_a_hand_computed_example() {
        // x = [2, −1, 0, 30]: −log σ(x) = log(1 + e^(−x)), −log(1 − σ(x)) = log(1 + e^x)
        let x = Tensor::new(&[[2f32], [-1.], [0.], [30.]], &Device::Cpu).unwrap();
        let softplus = |v: f64| (1.0 + v.exp()).ln();
        let real = (softplus(-2.0) + softplus(1.0) + 2f64.ln() + softplus(-30.0)) / 4.0;
        // log(1 + e^30) = 30 + log(1 + e^−30): no overflow in the stable form
        let fake = (softplus(2.0) + softplus(-1.0) + 2f64.ln() + 30.0 + softplus(-30.0)) / 4.0;
        for (target, expected) in [(1.0, real), (0.0, fake)] {
            let got = bce_with_logits(&x, target)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(
                (f64::from(got) - expected).abs() < 1e-6,
                "target {target}: {got} vs {expected}"
            );
        }
        // the gradient is (σ(x) − y)/n, as PyTorch's
        let v = candle_core::Var::new(&[2f32, -1.], &Device::Cpu).unwrap();
        let grads = bce_with_logits(v.as_tensor(), 1.0)
            .unwrap()
            .backward()
            .unwrap();
        let g = grads.get(v.as_tensor()).unwrap().to_vec1::<f32>().unwrap();
        let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
        assert!(
            (f64::from(g[0]) - (sig(2.0) - 1.0) / 2.0).abs() < 1e-6,
            "{g:?}"
        );
        assert!(
            (f64::from(g[1]) - (sig(-1.0) - 1.0) / 2.0).abs() < 1e-6,
            "{g:?}"
        );
    }

    #[test]
    fn the_loss_equals_a_hand_computed_example() {
        // T = 3, B = 1, D = 2: o = [[1, -2], [3, 0], [0, 2]], t = [[0, 0], [1, 1], [1, -1]].
        let o = Tensor::new(&[[[1f32, -2.]], [[3., 0.]], [[0., 2.]]], &Device::Cpu).unwrap();
        let t = Tensor::new(&[[[0f32, 0.]], [[1., 1.]], [[1., -1.]]], &Device::Cpu).unwrap();
        // |o − t| = 1, 2, 2, 1, 1, 3 → mean 10/6.
        // velocity: |3−1| + |0−(−2)| + |0−3| + |2−0| = 2 + 2 + 3 + 2 = 9 → α·9/6.
        // time-L2 per feature: sqrt(1 + 9 + 0) = √10, sqrt(4 + 0 + 4) = √8 → −β(√10 + √8)/6.
        let (alpha, beta) = (0.5, 2.0);
        let expected = 10.0 / 6.0 + alpha * 9.0 / 6.0 - beta * (10f64.sqrt() + 8f64.sqrt()) / 6.0;
        let got = custom_loss(&o, &t, alpha, beta)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(
            (f64::from(got) - expected).abs() < 1e-6,
            "{got} vs {expected}"
        );
    }

    #[test]
    fn the_velocity_term_runs_over_time_not_over_the_batch() {
        // Two batch items that differ from each other but are constant in time: no velocity cost.
        let o = Tensor::new(&[[[1f32], [5.]], [[1.], [5.]]], &Device::Cpu).unwrap();
        let with = custom_loss(&o, &o, 1.0, 0.0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert_eq!(with, 0.0);
    }

    #[test]
    fn the_velocity_match_term_equals_a_hand_computed_example() {
        // T = 3, B = 1, D = 2 as above: Δo = [2, 2], [−3, 2]; Δt = [1, 1], [0, −2]
        // |Δo − Δt| = 1, 1, 3, 4 → 9/6
        let o = Tensor::new(&[[[1f32, -2.]], [[3., 0.]], [[0., 2.]]], &Device::Cpu).unwrap();
        let t = Tensor::new(&[[[0f32, 0.]], [[1., 1.]], [[1., -1.]]], &Device::Cpu).unwrap();
        let got = velocity_match_loss(&o, &t)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((f64::from(got) - 9.0 / 6.0).abs() < 1e-6, "{got}");
        // an output offset by a constant from the target moves as it does: no cost
        let shifted = (&t + 0.5).unwrap();
        let zero = velocity_match_loss(&shifted, &t)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(zero.abs() < 1e-7, "{zero}");
    }
}
