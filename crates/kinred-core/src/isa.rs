//! The instruction sets the hot kernels run with (the LSTM, the dense networks, nearest-centroid
//! assignment, the tree ensembles' AVX-512 walk): [`Isa`], found once per process, and
//! `dispatch!`, the one way a kernel is compiled for each and run on the one a CPU has.
//!
//! One portable wheel is built for the x86-64 baseline (SSE2). A kernel is written once, generic
//! or `#[inline(always)]`; `dispatch!` compiles it a second and a third time inside
//! `#[target_feature]` functions, for AVX2 + FMA and for AVX-512, and calls the one its [`Isa`]
//! argument names, capped at what [`Isa::detect`] found. That call is this module's `unsafe`:
//! sound because the CPU was found to have the features. Rust never fuses a multiply and an add
//! by itself, so a kernel computes the same bits under every instruction set unless it asks for
//! `mul_add` (the LSTM's fused variant does).

use std::sync::OnceLock;

use crate::names::named_enum;

named_enum! {
    /// An instruction set a kernel can run with, narrowest first (`Ord` follows: each one's CPUs
    /// also run the ones before it).
    #[derive(PartialOrd, Ord)]
    pub enum Isa("isa") {
        /// x86-64 baseline (SSE2) or any other architecture: plain multiply and add.
        Baseline = "baseline",
        /// AVX2 with fused multiply-add (x86-64-v3).
        Avx2Fma = "avx2+fma",
        /// AVX-512 F and BW, with AVX2 and FMA (every AVX-512 CPU since Skylake-SP).
        Avx512 = "avx512",
    }
}

impl Isa {
    /// The widest variant this CPU supports, found on the first call.
    pub fn detect() -> Isa {
        static DETECTED: OnceLock<Isa> = OnceLock::new();
        *DETECTED.get_or_init(|| {
            #[cfg(target_arch = "x86_64")]
            {
                let avx2 = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
                let avx512 = std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512bw");
                if avx2 && avx512 {
                    return Isa::Avx512;
                }
                if avx2 {
                    return Isa::Avx2Fma;
                }
            }
            Isa::Baseline
        })
    }

    /// Whether this CPU can run the variant.
    pub fn is_available(self) -> bool {
        self <= Isa::detect()
    }
}

/// Defines `fn $name($isa: Isa, args…) -> R` (`-> R` optional) that evaluates one of three
/// expressions of the arguments: `baseline` as compiled for the crate's target, `avx2` inside a
/// function compiled for AVX2 + FMA, `avx512` inside one compiled for AVX-512 (F, BW, with AVX2
/// and FMA) — for `min($isa, Isa::detect())`, so a variant the CPU lacks never runs. The
/// expressions are usually the same `#[inline(always)]` kernel with other const parameters.
/// Const generic parameters of the function are passed on.
///
/// A kernel that exists only as `std::arch` code for wide instruction sets (the tree walks of
/// `gbdt::fast`, themselves `#[target_feature]` functions, called safely from the wrappers)
/// gives `avx512` and `otherwise`, or `avx2`, `avx512` and `otherwise`: what the CPUs without
/// those instruction sets evaluate instead.
///
/// ```text
/// isa::dispatch! {
///     /// One LSTM step: 1, 2 or 4 panels side by side, fused multiply-add where there is FMA.
///     fn step_on(isa, net: &LstmNet, state: &mut LstmState, x: &[f64], scratch: &mut Scratch) -> f64 {
///         baseline => step_kernel::<1, Plain>(net, state, x, scratch),
///         avx2 => step_kernel::<2, Fused>(net, state, x, scratch),
///         avx512 => step_kernel::<4, Fused>(net, state, x, scratch),
///     }
/// }
/// ```
macro_rules! dispatch {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident $(<$(const $g:ident: $gt:ty),+>)?($isa:ident $(, $arg:ident: $ty:ty)* $(,)?) $(-> $ret:ty)? {
            baseline => $baseline:expr,
            avx2 => $avx2:expr,
            avx512 => $avx512:expr $(,)?
        }
    ) => {
        $(#[$meta])*
        #[allow(unsafe_code)]
        $vis fn $name $(<$(const $g: $gt),+>)?($isa: $crate::isa::Isa $(, $arg: $ty)*) $(-> $ret)? {
            $crate::isa::dispatch!(@compiled "avx2,fma", avx2 [$($($g: $gt),+)?] ($($arg: $ty),*) [$($ret)?] $avx2);
            $crate::isa::dispatch!(@compiled "avx512f,avx512bw,avx2,fma", avx512 [$($($g: $gt),+)?] ($($arg: $ty),*) [$($ret)?] $avx512);
            match $isa.min($crate::isa::Isa::detect()) {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `Isa::detect` found AVX2 and FMA on this CPU.
                $crate::isa::Isa::Avx2Fma => unsafe { avx2 $(::<$($g),+>)?($($arg),*) },
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `Isa::detect` found AVX-512 F and BW, AVX2 and FMA on this CPU.
                $crate::isa::Isa::Avx512 => unsafe { avx512 $(::<$($g),+>)?($($arg),*) },
                _ => $baseline,
            }
        }
    };
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident($isa:ident $(, $arg:ident: $ty:ty)* $(,)?) $(-> $ret:ty)? {
            avx512 => $avx512:expr,
            otherwise => $otherwise:expr $(,)?
        }
    ) => {
        $(#[$meta])*
        #[allow(unsafe_code)]
        #[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))] // `otherwise` only
        $vis fn $name($isa: $crate::isa::Isa $(, $arg: $ty)*) $(-> $ret)? {
            $crate::isa::dispatch!(@compiled "avx512f,avx512bw,avx2,fma", avx512 [] ($($arg: $ty),*) [$($ret)?] $avx512);
            match $isa.min($crate::isa::Isa::detect()) {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: `Isa::detect` found AVX-512 F and BW, AVX2 and FMA on this CPU.
                $crate::isa::Isa::Avx512 => unsafe { avx512($($arg),*) },
                _ => $otherwise,
            }
        }
    };
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident($isa:ident $(, $arg:ident: $ty:ty)* $(,)?) $(-> $ret:ty)? {
            avx2 => $avx2:expr,
            avx512 => $avx512:expr,
            otherwise => $otherwise:expr $(,)?
        }
    ) => {
        $crate::isa::dispatch! {
            $(#[$meta])*
            $vis fn $name($isa $(, $arg: $ty)*) $(-> $ret)? {
                baseline => $otherwise,
                avx2 => $avx2,
                avx512 => $avx512,
            }
        }
    };
    // `fn $wrapper` evaluating `$body` with the instruction set's `$features` (x86-64 only)
    (@compiled $features:literal, $wrapper:ident [$($g:ident: $gt:ty),*] ($($arg:ident: $ty:ty),*) [$($ret:ty)?] $body:expr) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        fn $wrapper<$(const $g: $gt),*>($($arg: $ty),*) $(-> $ret)? {
            $body
        }
    };
}

pub(crate) use dispatch;

#[cfg(test)]
mod tests {
    use super::*;

    dispatch! {
        /// Which arm ran, and a const parameter passed on.
        fn which<const N: usize>(isa, scale: usize) -> (Isa, usize) {
            baseline => (Isa::Baseline, N * scale),
            avx2 => (Isa::Avx2Fma, N * scale),
            avx512 => (Isa::Avx512, N * scale),
        }
    }

    #[test]
    fn detection_is_cached_and_nested() {
        assert_eq!(Isa::detect(), Isa::detect());
        assert!(Isa::Baseline.is_available() && Isa::detect().is_available());
        for isa in Isa::ALL {
            assert_eq!(isa.is_available(), isa <= Isa::detect());
            assert_eq!(isa.name().parse::<Isa>().unwrap(), isa);
        }
        assert!(matches!("sse9".parse::<Isa>(), Err(crate::Error::Config { field: "isa", .. })));
    }

    dispatch! {
        /// Whether the AVX-512 arm ran.
        fn wide(isa, yes: bool) -> bool {
            avx512 => yes,
            otherwise => !yes,
        }
    }

    dispatch! {
        /// Which of the two wide arms ran, or None.
        fn vector(isa, k: u32) -> Option<(Isa, u32)> {
            avx2 => Some((Isa::Avx2Fma, k)),
            avx512 => Some((Isa::Avx512, k)),
            otherwise => None,
        }
    }

    #[test]
    fn dispatch_runs_the_arm_asked_for_capped_at_the_cpu() {
        for isa in Isa::ALL {
            let ran = isa.min(Isa::detect());
            assert_eq!(which::<3>(isa, 2), (ran, 6));
            assert_eq!(wide(isa, true), ran == Isa::Avx512);
            assert_eq!(vector(isa, 7), (ran != Isa::Baseline).then_some((ran, 7)));
        }
    }
}
