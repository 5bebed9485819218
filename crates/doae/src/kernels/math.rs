//! Branch-free scalar functions that LLVM vectorises inside the kernels' loops.

const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;

/// `exp(x)` for `x ≤ 0` (clamped at −87), within 5e-7 relative; NaN stays NaN.
#[inline(always)]
pub fn exp_neg(x: f32) -> f32 {
    // Not `x.max(-87.0)`: that would turn a NaN into e⁻⁸⁷ and hide it.
    let x = if x < -87.0 { -87.0 } else { x };
    // Round x·log2(e) to the nearest integer n with the 1.5·2²³ trick (vectorises, unlike
    // f32::round): the sum's low mantissa bits then hold n itself, so 2ⁿ is built from the
    // bits without a float → int cast (`as i32` saturates and compiles to scalar code).
    let shifted = x * LOG2E + 12_582_912.0;
    let n = shifted - 12_582_912.0;
    let n_bits = shifted.to_bits().wrapping_sub(0x4B40_0000); // n, two's complement
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(n_bits.wrapping_add(127) << 23)
}

/// `erf(x)`, Abramowitz & Stegun 7.1.26 (PyTorch's vectorised CPU `erf` uses the same
/// formula): absolute error 1.5e-7 in exact arithmetic, below 6e-7 in f32.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    erf_with_exp(x, exp_neg(-x * x))
}

/// [`erf`] given `exp(−x²)`.
#[inline(always)]
fn erf_with_exp(x: f32, exp_minus_x2: f32) -> f32 {
    const P: f32 = 0.327_591_1;
    const A1: f32 = 0.254_829_6;
    const A2: f32 = -0.284_496_74;
    const A3: f32 = 1.421_413_7;
    const A4: f32 = -1.453_152_1;
    const A5: f32 = 1.061_405_4;
    let t = 1.0 / (1.0 + P * x.abs());
    let poly = t * (A1 + t * (A2 + t * (A3 + t * (A4 + t * A5))));
    (1.0 - poly * exp_minus_x2).copysign(x)
}

const FRAC_1_SQRT_2: f32 = std::f32::consts::FRAC_1_SQRT_2;
/// 1/√(2π).
const FRAC_1_SQRT_2PI: f32 = 0.398_942_3;

/// GELU, the exact (erf) form: `x·Φ(x)`.
#[inline(always)]
pub fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x * FRAC_1_SQRT_2))
}

/// d GELU / dx = `Φ(x) + x·φ(x)`; `erf(x/√2)` and `φ(x)` share one `exp(−x²/2)`.
#[inline(always)]
pub fn gelu_grad(x: f32) -> f32 {
    let e = exp_neg(-0.5 * x * x);
    let cdf = 0.5 * (1.0 + erf_with_exp(x * FRAC_1_SQRT_2, e));
    cdf + x * FRAC_1_SQRT_2PI * e
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0f32;
        // Down to e^−80 (below, results approach the subnormal range and are ~0 for softmax).
        for i in 0..=80_000 {
            let x = -(i as f32) * 1e-3;
            let rel = (exp_neg(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
        }
        assert!(worst < 5e-7, "{worst}");
    }

    #[test]
    fn erf_and_gelu_match_f64_references() {
        // f64 references: libm's erf and a central difference of the f64 GELU.
        let gelu64 = |x: f64| 0.5 * x * (1.0 + libm::erf(x / std::f64::consts::SQRT_2));
        let (mut erf_err, mut gelu_err, mut grad_err) = (0f64, 0f64, 0f64);
        for i in -10_000..=10_000 {
            let x = i as f32 * 1e-3; // −10 … 10
            let x64 = x as f64;
            erf_err = erf_err.max((erf(x) as f64 - libm::erf(x64)).abs());
            gelu_err = gelu_err.max((gelu(x) as f64 - gelu64(x64)).abs() / x64.abs().max(1.0));
            let h = 1e-5;
            let reference = (gelu64(x64 + h) - gelu64(x64 - h)) / (2.0 * h);
            grad_err = grad_err.max((gelu_grad(x) as f64 - reference).abs());
        }
        assert!(erf_err < 6e-7, "erf {erf_err}");
        assert!(gelu_err < 3e-7, "gelu {gelu_err}");
        assert!(grad_err < 1e-6, "gelu' {grad_err}");
        assert_eq!(erf(f32::INFINITY), 1.0);
        assert_eq!(erf(f32::NEG_INFINITY), -1.0);
        assert_eq!(gelu(0.0), 0.0);
        assert!(exp_neg(f32::NAN).is_nan() && gelu(f32::NAN).is_nan() && gelu_grad(f32::NAN).is_nan());
    }
}
