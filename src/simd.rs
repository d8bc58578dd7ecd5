//! Numbers in SIMD lanes: the [`Real`] arithmetic the physics is written in, for `f64` and
//! for [`Lanes`] (L environments side by side), and the run-time choice of instruction set.
//!
//! Every operation on [`Lanes`] is the IEEE operation of `f64` applied lane by lane, and Rust
//! never contracts a multiply and an add into an FMA by itself, so a lane computes exactly
//! the bits one environment computes alone, whatever the lane count and the vector width
//! the compiler picks.

use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// The arithmetic the co-leader law, the link forces and the integrator are written in.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    /// Every lane x.
    fn splat(x: f64) -> Self;
    /// |x|.
    fn abs(self) -> Self;
    /// √x.
    fn sqrt(self) -> Self;
    /// `f64::max` lane by lane.
    fn max(self, o: Self) -> Self;
    /// `f64::min` lane by lane.
    fn min(self, o: Self) -> Self;
    /// Lane by lane: `yes` where `self <= bound`, else `no` (NaN compares false). A select,
    /// not arithmetic: the chosen lane's bits pass through unchanged.
    fn select_le(self, bound: Self, yes: Self, no: Self) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        f64::max(self, o)
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        f64::min(self, o)
    }
    #[inline(always)]
    fn select_le(self, bound: Self, yes: Self, no: Self) -> Self {
        if self <= bound { yes } else { no }
    }
}

/// L values of f64, one per environment of a lane group.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(transparent)]
pub struct Lanes<const L: usize>(pub [f64; L]);

impl<const L: usize> Default for Lanes<L> {
    #[inline(always)]
    fn default() -> Self {
        Lanes([0.0; L])
    }
}

impl<const L: usize> Lanes<L> {
    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let mut o = self.0;
        for z in o.iter_mut() {
            *z = f(*z);
        }
        Lanes(o)
    }
    #[inline(always)]
    fn zip(self, b: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut o = self.0;
        for l in 0..L {
            o[l] = f(o[l], b.0[l]);
        }
        Lanes(o)
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident, $atr:ident, $af:ident, $op:tt) => {
        impl<const L: usize> $tr for Lanes<L> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, b: Self) -> Self {
                self.zip(b, |x, y| x $op y)
            }
        }
        impl<const L: usize> $tr<Lanes<L>> for f64 {
            type Output = Lanes<L>;
            #[inline(always)]
            fn $f(self, b: Lanes<L>) -> Lanes<L> {
                b.map(|y| self $op y)
            }
        }
        impl<const L: usize> $atr for Lanes<L> {
            #[inline(always)]
            fn $af(&mut self, b: Self) {
                *self = self.zip(b, |x, y| x $op y);
            }
        }
    };
}

lane_op!(Add, add, AddAssign, add_assign, +);
lane_op!(Sub, sub, SubAssign, sub_assign, -);
lane_op!(Mul, mul, MulAssign, mul_assign, *);
lane_op!(Div, div, DivAssign, div_assign, /);

impl<const L: usize> Neg for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|x| -x)
    }
}

impl<const L: usize> Real for Lanes<L> {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Lanes([x; L])
    }
    #[inline(always)]
    fn abs(self) -> Self {
        self.map(f64::abs)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        self.zip(o, f64::max)
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        self.zip(o, f64::min)
    }
    #[inline(always)]
    fn select_le(self, bound: Self, yes: Self, no: Self) -> Self {
        let mut o = no.0;
        for l in 0..L {
            if self.0[l] <= bound.0[l] {
                o[l] = yes.0[l];
            }
        }
        Lanes(o)
    }
}

/// The instruction set the native batch's lane groups are compiled for, chosen once per
/// process at run time from the CPU's features, so that one build (one wheel) runs on any
/// x86-64 machine: the batch integrates its environments [`Simd::lanes`] at a time. The
/// default is [`Simd::Avx2`] wherever the CPU has AVX2 and FMA, also on AVX-512 machines,
/// where 8 lanes measured slower than 4 (`benchmarks/throughput.py`, docs/performance.md);
/// the environment variable `FVSA_SIMD` (`scalar`, `avx2` or `avx512`) chooses another
/// level, capped at what the CPU has. Results are bit-identical on every level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Simd {
    /// One environment at a time.
    Scalar,
    /// AVX2 and FMA: four environments in the four f64 lanes of a 256-bit register.
    Avx2,
    /// AVX-512F: eight environments in a 512-bit register.
    Avx512,
}

impl Simd {
    /// Every level, lowest first.
    pub const ALL: [Simd; 3] = [Simd::Scalar, Simd::Avx2, Simd::Avx512];

    /// The best level this CPU supports.
    pub fn detected() -> Simd {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma");
            if avx2 && std::arch::is_x86_feature_detected!("avx512f") {
                return Simd::Avx512;
            }
            if avx2 {
                return Simd::Avx2;
            }
        }
        Simd::Scalar
    }

    /// The level in use: `FVSA_SIMD`'s if it is set, else [`Simd::Avx2`], capped at
    /// [`Simd::detected`]. An unknown `FVSA_SIMD` is an error naming it; set but empty (or
    /// blank) is the default, as unset.
    pub fn active() -> crate::error::Result<Simd> {
        let wanted = match std::env::var("FVSA_SIMD") {
            Ok(v) if v.trim().is_empty() => Simd::Avx2,
            Ok(v) => Simd::from_name(v.trim()).ok_or_else(|| {
                crate::error::Error::value(
                    "FVSA_SIMD",
                    format!("must be one of scalar, avx2, avx512, got {v:?}"),
                )
            })?,
            Err(_) => Simd::Avx2,
        };
        Ok(wanted.min(Simd::detected()))
    }

    /// The level of a name (`scalar`, `avx2`, `avx512`).
    pub fn from_name(name: &str) -> Option<Simd> {
        Simd::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Simd::Scalar => "scalar",
            Simd::Avx2 => "avx2",
            Simd::Avx512 => "avx512",
        }
    }

    /// Environments per lane group.
    pub fn lanes(self) -> usize {
        match self {
            Simd::Scalar => 1,
            Simd::Avx2 => 4,
            Simd::Avx512 => 8,
        }
    }
}
