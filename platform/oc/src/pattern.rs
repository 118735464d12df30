//! Which second derivatives of a model can be nonzero at a point: a number type that carries,
//! beside its value, the set of directions it depends on and the set of pairs of directions its
//! Hessian may be nonzero in. One evaluation with it tells the derivative passes of
//! [`crate::derivs`] which pairs to differentiate — a third of them for the quadrotor — and it is
//! exact where it matters: it follows the branches the model takes at that very point, and
//! where it is unsure (a nonlinear function) it keeps the pair.
//!
//! The rules: a constant depends on nothing; direction i on {i}; a sum on the union of its
//! terms' sets, and so does its Hessian pattern; a product `a·b` adds the pairs
//! `dep(a) × dep(b)`; any other nonlinear function `g(a)` adds `dep(a) × dep(a)`; `|a|` and the
//! comparisons keep `a`'s pattern (their second derivatives vanish off the kink).

use num_dual::{DualNum, DualStruct, Mappable};
use num_traits::{FromPrimitive, Inv, Num, One, Signed, Zero};
use std::fmt;
use std::iter::{Product, Sum};
use std::ops::{
    Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Rem, RemAssign, Sub, SubAssign,
};

/// Most directions a [`Pattern`] tracks (one bit each).
pub const MAX_DIRECTIONS: usize = 32;

/// A value with the directions it depends on and its Hessian's possible nonzeros.
#[derive(Clone, Copy, Debug)]
pub struct Pattern {
    /// The value.
    pub re: f64,
    /// Bit i: the value depends on direction i.
    pub dep: u32,
    /// Bit j of row i: `∂²/∂i∂j` may be nonzero (symmetric).
    pub hess: [u32; MAX_DIRECTIONS],
}

impl Pattern {
    /// A constant.
    pub fn constant(re: f64) -> Self {
        Self {
            re,
            dep: 0,
            hess: [0; MAX_DIRECTIONS],
        }
    }
    /// Direction `i` itself, at value `re`.
    pub fn direction(re: f64, i: usize) -> Self {
        Self {
            dep: 1 << i,
            ..Self::constant(re)
        }
    }
    /// Whether `∂²/∂i∂j` may be nonzero.
    pub fn pair(&self, i: usize, j: usize) -> bool {
        self.hess[i] >> j & 1 == 1
    }
    /// A linear combination of `self` and `other` with value `re`.
    fn linear(&self, other: &Self, re: f64) -> Self {
        let mut hess = self.hess;
        for (h, o) in hess.iter_mut().zip(&other.hess) {
            *h |= o;
        }
        Self {
            re,
            dep: self.dep | other.dep,
            hess,
        }
    }
    /// `self` with the pairs `a × b` and `b × a` added.
    fn with_pairs(mut self, a: u32, b: u32) -> Self {
        for (sets, other) in [(a, b), (b, a)] {
            let mut bits = sets;
            while bits != 0 {
                let i = bits.trailing_zeros() as usize;
                self.hess[i] |= other;
                bits &= bits - 1;
            }
        }
        self
    }
    /// A product-like combination (`a·b`, `a/b`, `atan2`, …) with value `re`.
    fn product(&self, other: &Self, re: f64) -> Self {
        self.linear(other, re).with_pairs(self.dep, other.dep)
    }
    /// A nonlinear function of `self` with value `re`.
    fn nonlinear(&self, re: f64) -> Self {
        Self { re, ..*self }.with_pairs(self.dep, self.dep)
    }
    /// `self` scaled (or shifted) by a constant, with value `re`.
    fn affine(&self, re: f64) -> Self {
        Self { re, ..*self }
    }
}

impl PartialEq for Pattern {
    fn eq(&self, other: &Self) -> bool {
        self.re == other.re
    }
}
impl PartialOrd for Pattern {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        self.re.partial_cmp(&other.re)
    }
}
impl PartialEq<f64> for Pattern {
    fn eq(&self, other: &f64) -> bool {
        self.re == *other
    }
}
impl PartialOrd<f64> for Pattern {
    fn partial_cmp(&self, other: &f64) -> Option<std::cmp::Ordering> {
        self.re.partial_cmp(other)
    }
}
impl fmt::Display for Pattern {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.re)
    }
}

/// The four arithmetic operators (and `%`, kept nonlinear) between patterns, by value and by
/// reference, their assigning forms, and the same with `f64`.
macro_rules! binary {
    ($($Op:ident $op:ident $OpAssign:ident $op_assign:ident $combine:ident),*) => {$(
        impl $Op for Pattern {
            type Output = Pattern;
            fn $op(self, rhs: Pattern) -> Pattern {
                self.$combine(&rhs, self.re.$op(rhs.re))
            }
        }
        impl<'a> $Op<&'a Pattern> for Pattern {
            type Output = Pattern;
            fn $op(self, rhs: &'a Pattern) -> Pattern {
                self.$combine(rhs, self.re.$op(rhs.re))
            }
        }
        impl<'a> $Op<&'a Pattern> for &Pattern {
            type Output = Pattern;
            fn $op(self, rhs: &'a Pattern) -> Pattern {
                self.$combine(rhs, self.re.$op(rhs.re))
            }
        }
        impl $Op<f64> for Pattern {
            type Output = Pattern;
            fn $op(self, rhs: f64) -> Pattern {
                self.$combine(&Pattern::constant(rhs), self.re.$op(rhs))
            }
        }
        impl $Op<Pattern> for f64 {
            type Output = Pattern;
            fn $op(self, rhs: Pattern) -> Pattern {
                Pattern::constant(self).$combine(&rhs, self.$op(rhs.re))
            }
        }
        impl $OpAssign for Pattern {
            fn $op_assign(&mut self, rhs: Pattern) {
                *self = (*self).$op(rhs);
            }
        }
        impl<'a> $OpAssign<&'a Pattern> for Pattern {
            fn $op_assign(&mut self, rhs: &'a Pattern) {
                *self = (*self).$op(*rhs);
            }
        }
        impl $OpAssign<f64> for Pattern {
            fn $op_assign(&mut self, rhs: f64) {
                *self = (*self).$op(rhs);
            }
        }
    )*};
}
binary!(
    Add add AddAssign add_assign linear,
    Sub sub SubAssign sub_assign linear,
    Mul mul MulAssign mul_assign product,
    Div div DivAssign div_assign quotient,
    Rem rem RemAssign rem_assign product
);

impl Pattern {
    /// `a / b`: products with `1/b`, nonlinear in `b`.
    fn quotient(&self, other: &Self, re: f64) -> Self {
        self.product(other, re).with_pairs(other.dep, other.dep)
    }
}

impl Neg for Pattern {
    type Output = Pattern;
    fn neg(self) -> Pattern {
        self.affine(-self.re)
    }
}
impl Zero for Pattern {
    fn zero() -> Self {
        Self::constant(0.0)
    }
    fn is_zero(&self) -> bool {
        self.re == 0.0
    }
}
impl One for Pattern {
    fn one() -> Self {
        Self::constant(1.0)
    }
}
impl Num for Pattern {
    type FromStrRadixErr = <f64 as Num>::FromStrRadixErr;
    fn from_str_radix(s: &str, radix: u32) -> Result<Self, Self::FromStrRadixErr> {
        f64::from_str_radix(s, radix).map(Self::constant)
    }
}
impl Signed for Pattern {
    fn abs(&self) -> Self {
        self.affine(self.re.abs())
    }
    fn abs_sub(&self, other: &Self) -> Self {
        if self.re > other.re {
            *self - *other
        } else {
            Self::zero()
        }
    }
    fn signum(&self) -> Self {
        Self::constant(self.re.signum())
    }
    fn is_positive(&self) -> bool {
        self.re.is_sign_positive()
    }
    fn is_negative(&self) -> bool {
        self.re.is_sign_negative()
    }
}
impl Inv for Pattern {
    type Output = Pattern;
    fn inv(self) -> Pattern {
        self.recip()
    }
}
impl Sum for Pattern {
    fn sum<I: Iterator<Item = Pattern>>(iter: I) -> Self {
        iter.fold(Self::zero(), |a, b| a + b)
    }
}
impl<'a> Sum<&'a Pattern> for Pattern {
    fn sum<I: Iterator<Item = &'a Pattern>>(iter: I) -> Self {
        iter.fold(Self::zero(), |a, b| a + *b)
    }
}
impl Product for Pattern {
    fn product<I: Iterator<Item = Pattern>>(iter: I) -> Self {
        iter.fold(Self::one(), |a, b| a * b)
    }
}
impl<'a> Product<&'a Pattern> for Pattern {
    fn product<I: Iterator<Item = &'a Pattern>>(iter: I) -> Self {
        iter.fold(Self::one(), |a, b| a * *b)
    }
}
impl FromPrimitive for Pattern {
    fn from_i64(n: i64) -> Option<Self> {
        Some(Self::constant(n as f64))
    }
    fn from_u64(n: u64) -> Option<Self> {
        Some(Self::constant(n as f64))
    }
    fn from_f64(n: f64) -> Option<Self> {
        Some(Self::constant(n))
    }
}
impl From<f64> for Pattern {
    fn from(re: f64) -> Self {
        Self::constant(re)
    }
}
impl DualStruct for Pattern {
    type Real = f64;
    type Inner = f64;
    fn re(&self) -> f64 {
        self.re
    }
    fn from_inner(inner: &f64) -> Self {
        Self::constant(*inner)
    }
}
impl Mappable<Pattern> for Pattern {
    type Output<O> = O;
    fn map_dual<M: Fn(Pattern) -> O, O>(self, f: M) -> O {
        f(self)
    }
}

/// Nonlinear functions of one argument.
macro_rules! nonlinear {
    ($($f:ident),*) => {$(
        fn $f(&self) -> Self {
            self.nonlinear(self.re.$f())
        }
    )*};
}

impl DualNum for Pattern {
    type Primitive = f64;
    const NDERIV: usize = 2;
    type InnerDual = f64;
    fn from_re(re: f64) -> Self {
        Self::constant(re)
    }
    fn scale(self, factor: &f64) -> Self {
        self.affine(self.re * factor)
    }
    fn recip(&self) -> Self {
        self.nonlinear(self.re.recip())
    }
    fn powi(&self, n: i32) -> Self {
        match n {
            0 => Self::constant(1.0),
            1 => *self,
            _ => self.nonlinear(self.re.powi(n)),
        }
    }
    fn powf(&self, n: f64) -> Self {
        if n == 0.0 {
            Self::constant(1.0)
        } else if n == 1.0 {
            *self
        } else {
            self.nonlinear(self.re.powf(n))
        }
    }
    fn log(&self, base: f64) -> Self {
        self.nonlinear(self.re.log(base))
    }
    fn sin_cos(&self) -> (Self, Self) {
        (self.sin(), self.cos())
    }
    fn atan2(&self, other: Self) -> Self {
        let re = self.re.atan2(other.re);
        self.product(&other, re)
            .with_pairs(self.dep, self.dep)
            .with_pairs(other.dep, other.dep)
    }
    fn sph_j0(&self) -> Self {
        self.nonlinear(f64::sph_j0(&self.re))
    }
    fn sph_j1(&self) -> Self {
        self.nonlinear(f64::sph_j1(&self.re))
    }
    fn sph_j2(&self) -> Self {
        self.nonlinear(f64::sph_j2(&self.re))
    }
    fn mul_add(&self, a: Self, b: Self) -> Self {
        *self * a + b
    }
    fn powd(&self, exp: Self) -> Self {
        let re = self.re.powf(exp.re);
        self.product(&exp, re)
            .with_pairs(self.dep, self.dep)
            .with_pairs(exp.dep, exp.dep)
    }
    nonlinear!(
        sqrt, cbrt, exp, exp2, exp_m1, ln, log2, log10, ln_1p, sin, cos, tan, asin, acos, atan,
        sinh, cosh, tanh, asinh, acosh, atanh
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_and_functions_mark_their_pairs() {
        let (x, y, z) = (
            Pattern::direction(0.5, 0),
            Pattern::direction(2.0, 1),
            Pattern::direction(-1.0, 2),
        );
        // f = x·y + sin(z) + 3x: pairs (0,1), (1,0), (2,2); x alone is linear.
        let f = x * y + z.sin() + x * 3.0;
        assert_eq!(f.re, 0.5 * 2.0 + (-1.0f64).sin() + 1.5);
        assert_eq!(f.dep, 0b111);
        let pairs: Vec<(usize, usize)> = (0..3)
            .flat_map(|i| (0..3).map(move |j| (i, j)))
            .filter(|&(i, j)| f.pair(i, j))
            .collect();
        assert_eq!(pairs, [(0, 1), (1, 0), (2, 2)]);
        // y / x: nonlinear in x, bilinear in (x, y), linear in y.
        let q = y / x;
        assert!(q.pair(0, 0) && q.pair(0, 1) && !q.pair(1, 1));
        // Constants and |·| add nothing.
        let a = (x + 1.0).abs() * 2.0;
        assert_eq!(a.dep, 0b1);
        assert!(!a.pair(0, 0));
    }
}
