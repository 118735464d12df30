//! How many dual directions a [`Model`](crate::Model)'s exact derivatives use, chosen at compile
//! time.
//!
//! num-dual's static-size dual numbers are allocation-free but have their size in the type, so
//! every size a model may be differentiated with is a separate copy of its dynamics and costs in
//! machine code. A model names the sizes it needs ([`Model::Directions`](crate::Model)): one
//! [`Fixed`] size for a model of fixed dimensions, a few of them for one whose dimensions are read
//! at run time. The engine then instantiates exactly those — instead of every size it supports
//! for every model — which is what keeps the build time of a crate of models short.

/// A computation generic over the number of dual directions `K` (the engine's derivative
/// kernels). Not something a plugin implements.
pub trait Kernel: Sized {
    /// What the computation returns.
    type Output;
    /// Runs the computation with `K` directions (`K` ≥ the size it was dispatched for; the
    /// directions beyond it stay zero).
    fn run<const K: usize>(self) -> Self::Output;
}

/// A set of dual-direction counts (sizes), smallest first: [`Fixed`], or a tuple of them.
pub trait Directions: Send + Sync + 'static {
    /// The largest size of the set.
    const MAX: usize;
    /// Runs `kernel` with the smallest size of the set that holds `size` directions, or hands it
    /// back if none does.
    fn dispatch<T: Kernel>(size: usize, kernel: T) -> Result<T::Output, T>;
}

/// Exactly `K` directions: a model with `n + m = K` (sizes below `K` run padded with zeros).
#[derive(Clone, Copy, Debug, Default)]
pub struct Fixed<const K: usize>;

impl<const K: usize> Directions for Fixed<K> {
    const MAX: usize = K;
    fn dispatch<T: Kernel>(size: usize, kernel: T) -> Result<T::Output, T> {
        if size <= K {
            Ok(kernel.run::<K>())
        } else {
            Err(kernel)
        }
    }
}

/// Tuples of sizes, smallest first, try each in turn.
macro_rules! tuple_directions {
    ($($d:ident),+; $last:ident) => {
        impl<$($d: Directions,)+ $last: Directions> Directions for ($($d,)+ $last) {
            const MAX: usize = $last::MAX;
            fn dispatch<T: Kernel>(size: usize, kernel: T) -> Result<T::Output, T> {
                $( let kernel = match $d::dispatch(size, kernel) {
                    Ok(out) => return Ok(out),
                    Err(kernel) => kernel,
                }; )+
                $last::dispatch(size, kernel)
            }
        }
    };
}
tuple_directions!(A; B);
tuple_directions!(A, B; C);
tuple_directions!(A, B, C; D);
tuple_directions!(A, B, C, D; E);
tuple_directions!(A, B, C, D, E; F);

/// Runs `kernel` with the smallest size of `S` that holds `size` directions.
///
/// # Panics
/// If `size` exceeds `S::MAX`: the model declared sizes too small for its dimensions (a plugin
/// bug; plugins reject dimensions beyond their declared sizes when they are built).
pub(crate) fn dispatch<S: Directions, T: Kernel>(size: usize, what: &str, kernel: T) -> T::Output {
    match S::dispatch(size, kernel) {
        Ok(out) => out,
        Err(_) => panic!(
            "{what} = {size} exceeds the model's largest declared size {} (Model::Directions)",
            S::MAX
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reports the size it ran with.
    struct Size;
    impl Kernel for Size {
        type Output = usize;
        fn run<const K: usize>(self) -> usize {
            K
        }
    }

    #[test]
    fn the_smallest_size_that_holds_the_request_runs() {
        type Set = (Fixed<3>, Fixed<6>, Fixed<12>);
        assert_eq!(Set::dispatch(1, Size).ok(), Some(3));
        assert_eq!(Set::dispatch(3, Size).ok(), Some(3));
        assert_eq!(Set::dispatch(4, Size).ok(), Some(6));
        assert_eq!(Set::dispatch(12, Size).ok(), Some(12));
        assert!(Set::dispatch(13, Size).is_err());
        assert_eq!(Set::MAX, 12);
        assert_eq!(<Fixed<5>>::dispatch(5, Size).ok(), Some(5));
    }

    #[test]
    #[should_panic(expected = "n + m = 7 exceeds the model's largest declared size 6")]
    fn a_size_beyond_the_declared_ones_names_both() {
        dispatch::<Fixed<6>, _>(7, "n + m", Size);
    }
}
