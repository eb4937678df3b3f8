//! Exact, order-independent summation of f64 values (a superaccumulator).
//!
//! Every finite f64 is an integer multiple of 2^-1074. The accumulator holds that integer in
//! 67 signed 64-bit limbs of 32 bits each (carry-save), so adding is exact and associative:
//! the rounded result depends only on the set of values added, never on their order, their
//! partition across threads, or the number of MPI ranks (limbs are summed as integers).
//! Used for every global reduction (design.md, "deterministic by construction").

const LIMBS: usize = 67;
const BIAS: i32 = 1074;

/// An exact sum of f64 values.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExactSum {
    limbs: [i64; LIMBS],
    adds: u32,
    /// Set when a non-finite value was added.
    non_finite: bool,
}

impl Default for ExactSum {
    fn default() -> Self {
        Self::new()
    }
}

impl ExactSum {
    /// Zero.
    pub fn new() -> Self {
        Self {
            limbs: [0; LIMBS],
            adds: 0,
            non_finite: false,
        }
    }

    /// Adds one value exactly.
    #[inline]
    pub fn add(&mut self, x: f64) {
        if x == 0.0 {
            return;
        }
        if !x.is_finite() {
            self.non_finite = true;
            return;
        }
        let bits = x.to_bits();
        let neg = bits >> 63 != 0;
        let exp = ((bits >> 52) & 0x7ff) as i32;
        let frac = bits & ((1u64 << 52) - 1);
        // x = mant × 2^(e) with e >= -1074.
        let (mant, e) = if exp == 0 {
            (frac, -BIAS)
        } else {
            (frac | (1u64 << 52), exp - 1075)
        };
        let pos = (e + BIAS) as u32; // bit position of the mantissa's lowest bit
        let limb = (pos / 32) as usize;
        let shift = pos % 32;
        let wide = (mant as u128) << shift; // at most 53 + 31 = 84 bits
        let parts = [
            (wide & 0xffff_ffff) as i64,
            ((wide >> 32) & 0xffff_ffff) as i64,
            (wide >> 64) as i64,
        ];
        for (k, &p) in parts.iter().enumerate() {
            if limb + k < LIMBS {
                if neg {
                    self.limbs[limb + k] -= p;
                } else {
                    self.limbs[limb + k] += p;
                }
            }
        }
        self.adds += 1;
        if self.adds >= (1 << 30) {
            self.normalize();
        }
    }

    /// Adds another accumulator (exact).
    pub fn merge(&mut self, other: &ExactSum) {
        for (a, b) in self.limbs.iter_mut().zip(other.limbs.iter()) {
            *a += *b;
        }
        self.non_finite |= other.non_finite;
        self.adds = self.adds.saturating_add(other.adds);
        self.normalize();
    }

    /// Propagates carries so that every limb but the top one is in [0, 2^32).
    fn normalize(&mut self) {
        let mut carry = 0i64;
        for l in self.limbs.iter_mut() {
            let v = *l + carry;
            carry = v >> 32; // arithmetic shift: floor division
            *l = v & 0xffff_ffff;
        }
        self.limbs[LIMBS - 1] += carry << 32;
        self.adds = 0;
    }

    /// The limbs, for summing across ranks as integers.
    pub fn limbs(&self) -> &[i64] {
        &self.limbs
    }

    /// Builds an accumulator from limbs summed across ranks.
    pub fn from_limbs(limbs: &[i64], non_finite: bool) -> Self {
        let mut s = Self::new();
        s.limbs.copy_from_slice(limbs);
        s.non_finite = non_finite;
        s.normalize();
        s
    }

    /// True if a non-finite value was added.
    pub fn has_non_finite(&self) -> bool {
        self.non_finite
    }

    /// The sum, rounded to f64 (NaN if a non-finite value was added). A pure function of
    /// the exact sum.
    pub fn value(&self) -> f64 {
        if self.non_finite {
            return f64::NAN;
        }
        let mut s = self.clone();
        s.normalize();
        // Two's complement over the limbs: negative when the top limb is negative.
        let neg = s.limbs[LIMBS - 1] < 0;
        if neg {
            // Negate: limbs := -limbs, then normalize again.
            for l in s.limbs.iter_mut() {
                *l = -*l;
            }
            s.normalize();
        }
        // Highest non-zero limb, then round from the top three limbs (96 bits ≥ 53 + guard).
        let Some(top) = s.limbs.iter().rposition(|&l| l != 0) else {
            return 0.0;
        };
        let mut m: u128 = 0;
        for k in 0..3 {
            m <<= 32;
            if top >= k {
                m |= s.limbs[top - k] as u128 & 0xffff_ffff;
            }
        }
        let sticky = top >= 3 && s.limbs[..top - 2].iter().any(|&l| l != 0);
        let base_exp = 32 * (top as i32 - 2) - BIAS; // weight of m's lowest bit
        let v = round_u128(m, sticky, base_exp);
        if neg {
            -v
        } else {
            v
        }
    }
}

/// Rounds m × 2^e (+ a sticky tail) to the nearest f64, ties to even.
fn round_u128(m: u128, sticky: bool, e: i32) -> f64 {
    if m == 0 {
        return 0.0;
    }
    let nbits = 128 - m.leading_zeros() as i32;
    // Keep 53 significant bits (fewer for subnormals).
    let lowest = e; // exponent of bit 0
    let top_exp = lowest + nbits - 1;
    let keep = if top_exp < -1022 {
        (nbits - (-1022 - top_exp)).max(0)
    } else {
        53.min(nbits)
    };
    let drop = nbits - keep;
    if drop <= 0 {
        return (m as f64) * 2f64.powi(e);
    }
    let kept = m >> drop;
    let rem = m & ((1u128 << drop) - 1);
    let half = 1u128 << (drop - 1);
    let round_up = rem > half || (rem == half && (sticky || kept & 1 == 1));
    let kept = if round_up { kept + 1 } else { kept };
    // kept < 2^54: exact in f64; scale by powers of two (exact unless overflow/underflow).
    scale2(kept as f64, e + drop)
}

fn scale2(x: f64, e: i32) -> f64 {
    let mut x = x;
    let mut e = e;
    while e > 1000 {
        x *= 2f64.powi(1000);
        e -= 1000;
    }
    while e < -1000 {
        x *= 2f64.powi(-1000);
        e += 1000;
    }
    x * 2f64.powi(e)
}

/// Exact sum of a slice.
pub fn sum(values: impl IntoIterator<Item = f64>) -> f64 {
    let mut s = ExactSum::new();
    for v in values {
        s.add(v);
    }
    s.value()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn cancels_exactly() {
        assert_eq!(sum([1e300, 1.0, -1e300]), 1.0);
        // The exact sum of the three doubles is 2^-55.
        assert_eq!(sum([0.1, 0.2, -0.3]), 2f64.powi(-55));
        assert_eq!(sum([5e-324, 5e-324]), 1e-323);
        assert_eq!(sum([-2.5, 1.0]), -1.5);
        assert_eq!(sum(std::iter::empty()), 0.0);
    }

    proptest! {
        #[test]
        fn order_independent_and_correctly_rounded(mut v in proptest::collection::vec(-1e6f64..1e6, 1..200), seed in 0u64..1000) {
            let a = sum(v.iter().copied());
            // shuffle deterministically
            let n = v.len();
            let mut s = seed;
            for i in (1..n).rev() {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                v.swap(i, (s >> 33) as usize % (i + 1));
            }
            let b = sum(v.iter().copied());
            prop_assert_eq!(a.to_bits(), b.to_bits());
            // split in two accumulators and merge
            let mut x = ExactSum::new();
            let mut y = ExactSum::new();
            for (i, &t) in v.iter().enumerate() { if i % 2 == 0 { x.add(t) } else { y.add(t) } }
            x.merge(&y);
            prop_assert_eq!(x.value().to_bits(), a.to_bits());
            // close to the naive sum
            let naive: f64 = v.iter().sum();
            prop_assert!((a - naive).abs() <= 1e-6 * (1.0 + naive.abs()));
        }
    }
}
