//! Metamorph's PPO loss head, fused with its gradient wrt `mu` and `val`.
//!
//! logp = Σ_valid −½((a − mu)/std)² − ln std − ½ ln 2π; ratio = exp(logp − logp_old);
//! pi_loss = −mean(min(ratio·adv, clip(ratio, 1 ± ε)·adv));
//! v_clip = val_old + clip(val − val_old, ±ε_v);
//! val_loss = ½·mean(max((val − ret)², (v_clip − ret)²));
//! loss = value_coef·val_loss + pi_loss; approx_kl = mean(logp_old − logp).
//! Ties of min/max split the gradient in half and clamp passes it on its
//! closed interval, as PyTorch's autograd does.
use super::float::Float;

const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// `[B]` log-densities of `act` under N(mu, std²), summed over valid slots.
pub fn gaussian_logp<F: Float>(
    mu: &[F],
    act: &[F],
    act_mask: &[F],
    std: F,
    b: usize,
    a: usize,
) -> Vec<F> {
    assert_eq!(mu.len(), b * a, "gaussian_logp: mu length");
    assert_eq!(act.len(), b * a, "gaussian_logp: act length");
    assert_eq!(act_mask.len(), b * a, "gaussian_logp: act_mask length");
    let c = std.ln() + F::from_f64(HALF_LN_2PI);
    let half = F::from_f64(0.5);
    (0..b)
        .map(|i| {
            let mut s = F::ZERO;
            for j in i * a..(i + 1) * a {
                if act_mask[j] < half {
                    let z = (act[j] - mu[j]) / std;
                    s += -half * z * z - c;
                }
            }
            s
        })
        .collect()
}

/// Scalars and gradients of the PPO head.
pub struct PpoHeadF<F> {
    pub dmu: Vec<F>,
    pub dval: Vec<F>,
    pub logp: Vec<F>,
    /// loss, pi_loss, val_loss, approx_kl.
    pub scalars: [F; 4],
}

/// Inputs as slices: `act`, `act_mask` `[B, A]`; the rest `[B]`.
pub struct PpoBatchF<'a, F> {
    pub act: &'a [F],
    pub act_mask: &'a [F],
    pub logp_old: &'a [F],
    pub val_old: &'a [F],
    pub ret: &'a [F],
    pub adv: &'a [F],
}

/// d min(x, y)/dx as PyTorch's autograd gives it.
fn dmin_dx<F: Float>(x: F, y: F) -> F {
    if x < y {
        F::ONE
    } else if x > y {
        F::ZERO
    } else {
        F::from_f64(0.5)
    }
}

#[allow(clippy::too_many_arguments)]
pub fn ppo_head<F: Float>(
    mu: &[F],
    val: &[F],
    batch: &PpoBatchF<'_, F>,
    std: F,
    clip_eps: F,
    value_clip_eps: F,
    value_coef: F,
    b: usize,
    a: usize,
) -> PpoHeadF<F> {
    for (name, v) in [
        ("val", val),
        ("logp_old", batch.logp_old),
        ("val_old", batch.val_old),
        ("ret", batch.ret),
        ("adv", batch.adv),
    ] {
        assert_eq!(v.len(), b, "ppo_head: {name} must be [B, 1]");
    }
    let logp = gaussian_logp(mu, batch.act, batch.act_mask, std, b, a);
    let inv_b = F::ONE / F::from_f64(b.max(1) as f64);
    let half = F::from_f64(0.5);
    let inv_var = F::ONE / (std * std);
    let mut dmu = vec![F::ZERO; b * a];
    let mut dval = vec![F::ZERO; b];
    // Sums in f64, in sample order.
    let (mut pi_sum, mut v_sum, mut kl_sum) = (0f64, 0f64, 0f64);
    for i in 0..b {
        let adv = batch.adv[i];
        let ratio = (logp[i] - batch.logp_old[i]).exp();
        let lo = F::ONE - clip_eps;
        let hi = F::ONE + clip_eps;
        let clipped = ratio.max(lo).min(hi);
        let (s1, s2) = (ratio * adv, clipped * adv);
        pi_sum += s1.min(s2).to_f64();
        kl_sum += (batch.logp_old[i] - logp[i]).to_f64();
        // d surr / d ratio through min's two branches; clamp passes on [lo, hi].
        let in_clip = if ratio >= lo && ratio <= hi {
            F::ONE
        } else {
            F::ZERO
        };
        let dsurr_dratio = dmin_dx(s1, s2) * adv + dmin_dx(s2, s1) * adv * in_clip;
        // d pi_loss / d logp = −(1/B)·dsurr/dratio·ratio.
        let dlogp = -inv_b * dsurr_dratio * ratio;
        for j in i * a..(i + 1) * a {
            if batch.act_mask[j] < half {
                dmu[j] = dlogp * (batch.act[j] - mu[j]) * inv_var;
            }
        }
        let (v, vo, r) = (val[i], batch.val_old[i], batch.ret[i]);
        let delta = v - vo;
        let v_clip = vo + delta.max(-value_clip_eps).min(value_clip_eps);
        let (l1, l2) = ((v - r) * (v - r), (v_clip - r) * (v_clip - r));
        v_sum += l1.max(l2).to_f64();
        let d_in = if delta >= -value_clip_eps && delta <= value_clip_eps {
            F::ONE
        } else {
            F::ZERO
        };
        // max(x, y) = −min(−x, −y): the same tie rule.
        let dl = dmin_dx(-l1, -l2) * F::from_f64(2.0) * (v - r)
            + dmin_dx(-l2, -l1) * F::from_f64(2.0) * (v_clip - r) * d_in;
        dval[i] = value_coef * half * inv_b * dl;
    }
    let nb = b.max(1) as f64;
    let pi_loss = -pi_sum / nb;
    let val_loss = 0.5 * v_sum / nb;
    let loss = value_coef.to_f64() * val_loss + pi_loss;
    PpoHeadF {
        dmu,
        dval,
        logp,
        scalars: [
            F::from_f64(loss),
            F::from_f64(pi_loss),
            F::from_f64(val_loss),
            F::from_f64(kl_sum / nb),
        ],
    }
}
