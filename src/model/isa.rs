//! Which instruction set the hand-written kernels run on: the best this CPU has, or a lower one
//! forced with `FLEXMOGEN_ISA=generic|avx2|avx512|amx` (read once), so that any machine can measure
//! the path most users' CPUs take (AVX2 and FMA, no AVX-512, no AMX tiles).

use std::sync::OnceLock;

/// Instruction sets in the order each extends the last.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Isa {
    /// Plain Rust as the compiler's baseline target builds it (SSE2 on x86-64, NEON on aarch64).
    Generic,
    /// AVX2 with FMA: 8 lanes.
    Avx2,
    /// AVX-512 F and BW: 16 lanes.
    Avx512,
    /// AVX-512 with AMX bf16 tiles for the matrix products.
    Amx,
}

impl Isa {
    pub const ALL: [Isa; 4] = [Isa::Generic, Isa::Avx2, Isa::Avx512, Isa::Amx];

    pub fn name(self) -> &'static str {
        match self {
            Isa::Generic => "generic",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
            Isa::Amx => "amx",
        }
    }

    /// This instruction set, or the best this CPU runs where it is higher: what a kernel asked for
    /// `self` may safely execute.
    pub fn here(self) -> Isa {
        self.min(detected())
    }

    pub fn parse(s: &str) -> Option<Isa> {
        Isa::ALL
            .into_iter()
            .find(|i| i.name().eq_ignore_ascii_case(s.trim()))
    }
}

/// The best instruction set of this CPU (AMX also needs the kernel's permission for the tile
/// state: [`tiles_permitted`]).
pub fn detected() -> Isa {
    static D: OnceLock<Isa> = OnceLock::new();
    *D.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let avx512 = std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512bw");
            if avx512 && tiles_permitted() {
                return Isa::Amx;
            }
            if avx512 {
                return Isa::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Generic
    })
}

/// The instruction set the kernels use: [`detected`], lowered by `FLEXMOGEN_ISA` when it names a
/// lower one. A higher one than the CPU has cannot run and is ignored with a warning.
pub fn active() -> Isa {
    static A: OnceLock<Isa> = OnceLock::new();
    *A.get_or_init(|| {
        let best = detected();
        match std::env::var("FLEXMOGEN_ISA") {
            Ok(v) if !v.trim().is_empty() => match Isa::parse(&v) {
                Some(want) if want <= best => want,
                Some(want) => {
                    eprintln!(
                        "FLEXMOGEN_ISA={}: this CPU has {} at most; using {}",
                        want.name(),
                        best.name(),
                        best.name()
                    );
                    best
                }
                None => {
                    eprintln!(
                        "FLEXMOGEN_ISA={v}: not one of generic, avx2, avx512, amx; using {}",
                        best.name()
                    );
                    best
                }
            },
            _ => best,
        }
    })
}

/// Whether this CPU and OS run AMX bf16 tile products (cpuid, AVX-512 for the conversions, and
/// the kernel's permission for the tile state, asked once).
#[cfg(target_arch = "x86_64")]
pub fn tiles_permitted() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        if !(std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512bw"))
        {
            return false;
        }
        // CPUID.(7,0):EDX bit 22 = AMX-BF16, bit 24 = AMX-TILE.
        let edx = std::arch::x86_64::__cpuid_count(7, 0).edx;
        if edx & (1 << 22) == 0 || edx & (1 << 24) == 0 {
            return false;
        }
        const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
        const XFEATURE_XTILEDATA: libc::c_long = 18;
        // SAFETY: a plain syscall with integer arguments; failure is reported by its return value.
        unsafe {
            libc::syscall(
                libc::SYS_arch_prctl,
                ARCH_REQ_XCOMP_PERM,
                XFEATURE_XTILEDATA,
            ) == 0
        }
    })
}

/// No AMX outside x86-64.
#[cfg(not(target_arch = "x86_64"))]
pub fn tiles_permitted() -> bool {
    false
}

/// Every instruction set this CPU runs, lowest first (for parity tests and benchmarks).
pub fn runnable() -> Vec<Isa> {
    Isa::ALL.into_iter().filter(|&i| i <= detected()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_order_by_extension() {
        for i in Isa::ALL {
            assert_eq!(Isa::parse(i.name()), Some(i));
        }
        assert_eq!(Isa::parse(" AVX2 "), Some(Isa::Avx2));
        assert_eq!(Isa::parse("neon"), None);
        assert!(Isa::Generic < Isa::Avx2 && Isa::Avx2 < Isa::Avx512 && Isa::Avx512 < Isa::Amx);
        assert!(runnable().contains(&Isa::Generic));
        assert!(active() <= detected());
    }
}
