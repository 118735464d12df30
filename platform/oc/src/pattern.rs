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

/// A value with the directions it depends on and its Hessian's possible nonzeros in its first
/// `ROWS` rows (none for a [`Dependence`]).
#[derive(Clone, Copy, Debug)]
pub struct Pattern<const ROWS: usize = MAX_DIRECTIONS> {
    /// The value.
    pub re: f64,
    /// Bit i: the value depends on direction i.
    pub dep: u32,
    /// Bit j of row i: `∂²/∂i∂j` may be nonzero (symmetric).
    pub hess: [u32; ROWS],
}

/// A [`Pattern`] of first-order dependence only: what a value depends on at all, as cheap to
/// carry as a dual number.
pub type Dependence = Pattern<0>;

impl<const ROWS: usize> Pattern<ROWS> {
    /// A constant.
    pub fn constant(re: f64) -> Self {
        Self {
            re,
            dep: 0,
            hess: [0; ROWS],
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
        self.hess.get(i).is_some_and(|row| row >> j & 1 == 1)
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
                if let Some(row) = self.hess.get_mut(i) {
                    *row |= other;
                }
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

impl<const R: usize> PartialEq for Pattern<R> {
    fn eq(&self, other: &Self) -> bool {
        self.re == other.re
    }
}
impl<const R: usize> PartialOrd for Pattern<R> {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        self.re.partial_cmp(&other.re)
    }
}
impl<const R: usize> PartialEq<f64> for Pattern<R> {
    fn eq(&self, other: &f64) -> bool {
        self.re == *other
    }
}
impl<const R: usize> PartialOrd<f64> for Pattern<R> {
    fn partial_cmp(&self, other: &f64) -> Option<std::cmp::Ordering> {
        self.re.partial_cmp(other)
    }
}
impl<const R: usize> fmt::Display for Pattern<R> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.re)
    }
}

/// The four arithmetic operators (and `%`, kept nonlinear) between patterns, by value and by
/// reference, their assigning forms, and the same with `f64`.
macro_rules! binary {
    ($($Op:ident $op:ident $OpAssign:ident $op_assign:ident $combine:ident),*) => {$(
        impl<const R: usize> $Op for Pattern<R> {
            type Output = Pattern<R>;
            fn $op(self, rhs: Pattern<R>) -> Pattern<R> {
                self.$combine(&rhs, self.re.$op(rhs.re))
            }
        }
        impl<'a, const R: usize> $Op<&'a Pattern<R>> for Pattern<R> {
            type Output = Pattern<R>;
            fn $op(self, rhs: &'a Pattern<R>) -> Pattern<R> {
                self.$combine(rhs, self.re.$op(rhs.re))
            }
        }
        impl<'a, const R: usize> $Op<&'a Pattern<R>> for &Pattern<R> {
            type Output = Pattern<R>;
            fn $op(self, rhs: &'a Pattern<R>) -> Pattern<R> {
                self.$combine(rhs, self.re.$op(rhs.re))
            }
        }
        impl<const R: usize> $Op<f64> for Pattern<R> {
            type Output = Pattern<R>;
            fn $op(self, rhs: f64) -> Pattern<R> {
                self.$combine(&Pattern::constant(rhs), self.re.$op(rhs))
            }
        }
        impl<const R: usize> $Op<Pattern<R>> for f64 {
            type Output = Pattern<R>;
            fn $op(self, rhs: Pattern<R>) -> Pattern<R> {
                Pattern::constant(self).$combine(&rhs, self.$op(rhs.re))
            }
        }
        impl<const R: usize> $OpAssign for Pattern<R> {
            fn $op_assign(&mut self, rhs: Pattern<R>) {
                *self = (*self).$op(rhs);
            }
        }
        impl<'a, const R: usize> $OpAssign<&'a Pattern<R>> for Pattern<R> {
            fn $op_assign(&mut self, rhs: &'a Pattern<R>) {
                *self = (*self).$op(*rhs);
            }
        }
        impl<const R: usize> $OpAssign<f64> for Pattern<R> {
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

impl<const R: usize> Pattern<R> {
    /// `a / b`: products with `1/b`, nonlinear in `b`.
    fn quotient(&self, other: &Self, re: f64) -> Self {
        self.product(other, re).with_pairs(other.dep, other.dep)
    }
}

impl<const R: usize> Neg for Pattern<R> {
    type Output = Pattern<R>;
    fn neg(self) -> Pattern<R> {
        self.affine(-self.re)
    }
}
impl<const R: usize> Zero for Pattern<R> {
    fn zero() -> Self {
        Self::constant(0.0)
    }
    fn is_zero(&self) -> bool {
        self.re == 0.0
    }
}
impl<const R: usize> One for Pattern<R> {
    fn one() -> Self {
        Self::constant(1.0)
    }
}
impl<const R: usize> Num for Pattern<R> {
    type FromStrRadixErr = <f64 as Num>::FromStrRadixErr;
    fn from_str_radix(s: &str, radix: u32) -> Result<Self, Self::FromStrRadixErr> {
        f64::from_str_radix(s, radix).map(Self::constant)
    }
}
impl<const R: usize> Signed for Pattern<R> {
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
impl<const R: usize> Inv for Pattern<R> {
    type Output = Pattern<R>;
    fn inv(self) -> Pattern<R> {
        self.recip()
    }
}
impl<const R: usize> Sum for Pattern<R> {
    fn sum<I: Iterator<Item = Pattern<R>>>(iter: I) -> Self {
        iter.fold(Self::zero(), |a, b| a + b)
    }
}
impl<'a, const R: usize> Sum<&'a Pattern<R>> for Pattern<R> {
    fn sum<I: Iterator<Item = &'a Pattern<R>>>(iter: I) -> Self {
        iter.fold(Self::zero(), |a, b| a + *b)
    }
}
impl<const R: usize> Product for Pattern<R> {
    fn product<I: Iterator<Item = Pattern<R>>>(iter: I) -> Self {
        iter.fold(Self::one(), |a, b| a * b)
    }
}
impl<'a, const R: usize> Product<&'a Pattern<R>> for Pattern<R> {
    fn product<I: Iterator<Item = &'a Pattern<R>>>(iter: I) -> Self {
        iter.fold(Self::one(), |a, b| a * *b)
    }
}
impl<const R: usize> FromPrimitive for Pattern<R> {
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
impl<const R: usize> From<f64> for Pattern<R> {
    fn from(re: f64) -> Self {
        Self::constant(re)
    }
}
impl<const R: usize> DualStruct for Pattern<R> {
    type Real = f64;
    type Inner = f64;
    fn re(&self) -> f64 {
        self.re
    }
    fn from_inner(inner: &f64) -> Self {
        Self::constant(*inner)
    }
}
impl<const R: usize> Mappable<Pattern<R>> for Pattern<R> {
    type Output<O> = O;
    fn map_dual<M: Fn(Pattern<R>) -> O, O>(self, f: M) -> O {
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

impl<const R: usize> DualNum for Pattern<R> {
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
        let (x, y, z): (Pattern, Pattern, Pattern) = (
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
        // A Dependence keeps the dependencies and no pairs.
        let (u, v) = (Dependence::direction(1.0, 0), Dependence::direction(2.0, 3));
        let w = (u * v).tanh() + 4.0;
        assert_eq!((w.dep, w.hess.len()), (0b1001, 0));
        assert!(!w.pair(0, 3));
    }
}
