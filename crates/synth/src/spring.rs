//! Critically damped springs: the smooth, overshoot-free way every gesture layer follows its targets.

/// Follow a piecewise-constant `target` (one value per frame) with a critically damped spring of natural
/// angular frequency `omega` (rad/s), starting at rest on `target[0]`. Uses the exact solution over each
/// frame step, so it is stable for any `omega` and frame rate.
pub fn follow(target: &[f64], omega: f64, fps: f64) -> Vec<f64> {
    let dt = 1.0 / fps;
    let decay = (-omega * dt).exp();
    let Some(&first) = target.first() else {
        return Vec::new();
    };
    let (mut x, mut v) = (first, 0.0);
    target
        .iter()
        .map(|&goal| {
            // x(t) = goal + (c1 + c2·t)·e^(−ωt), with c1 = x0 − goal, c2 = v0 + ω·c1.
            let c1 = x - goal;
            let c2 = v + omega * c1;
            x = goal + (c1 + c2 * dt) * decay;
            v = (c2 - omega * (c1 + c2 * dt)) * decay;
            x
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_is_followed_without_overshoot_and_settles() {
        let mut target = vec![0.0; 10];
        target.extend(vec![1.0; 290]);
        let x = follow(&target, 10.0, 60.0);
        assert!(x[..10].iter().all(|&v| v == 0.0));
        assert!(x.iter().all(|&v| (0.0..=1.0).contains(&v)));
        assert!(x.windows(2).all(|w| w[1] >= w[0]));
        assert!((x[299] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn matches_the_closed_form_step_response() {
        // Step response of a critically damped spring from rest: 1 − (1 + ωt)·e^(−ωt).
        let (omega, fps) = (7.0, 60.0);
        let mut target = vec![0.0];
        target.extend(vec![1.0; 120]);
        let x = follow(&target, omega, fps);
        for (k, &xk) in x.iter().enumerate().skip(1) {
            let t = k as f64 / fps;
            let expected = 1.0 - (1.0 + omega * t) * (-omega * t).exp();
            assert!(
                (xk - expected).abs() < 1e-12,
                "frame {k}: {xk} vs {expected}"
            );
        }
    }
}
