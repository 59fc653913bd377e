//! The scalar the control law is written in: one agent (`f64`) or W agents side by side
//! ([`Lanes<W>`]), and the CPU paths that run the lanes.
//!
//! The law ([`law::closed_loop`](crate::law::closed_loop)) is generic over [`Real`], so it is written
//! once; the engine runs it on `Lanes<W>` for W agents at a time and on `f64` for the rest. A lane
//! operation is the same IEEE-754 operation on each lane (a plain loop over `[f64; W]` that the compiler
//! turns into SSE2, AVX2 or AVX-512 instructions), Rust never contracts a * b + c into a fused
//! multiply-add, tanh and ln cosh are libm's lane by lane, and sine is [`crate::sine`]'s plain lane
//! arithmetic: so every agent's result is bitwise the same on every path, for every W, and as `f64`
//! code. The tests compare the paths bit for bit. One thing is written with AVX2 instructions directly:
//! turning a run of eight records into lane form ([`gather_run`]) and back ([`scatter_run`]),
//! transposes that move bits and so change none.
//!
//! Theory: docs/theory.md, section 17 (lanes).

use nalgebra::{SMatrix, SVector};
use num_traits::{One, Zero};
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};
use std::sync::atomic::{AtomicU8, Ordering};

/// The scalar of the law: `f64`, or [`Lanes<W>`] (W agents, one per lane).
pub trait Real:
    nalgebra::Scalar
    + Copy
    + Zero
    + One
    + nalgebra::ClosedAddAssign
    + nalgebra::ClosedSubAssign
    + nalgebra::ClosedMulAssign
    + nalgebra::ClosedDivAssign
    + Neg<Output = Self>
{
    /// x in every lane.
    fn splat(x: f64) -> Self;
    /// The correctly rounded square root, lane by lane.
    fn sqrt(self) -> Self;
    /// `then` in the lanes where `self != 0`, `otherwise` in the others (both are computed).
    fn select_nonzero(self, then: Self, otherwise: Self) -> Self;
    /// `then` in the lanes where `!(self <= 0)` (positive or NaN), `otherwise` in the others.
    fn select_not_positive_or(self, then: Self, otherwise: Self) -> Self;
    /// Whether some lane has `!(self <= 0)` (positive or NaN).
    fn any_not_at_most_zero(self) -> bool;
    /// f64::max, lane by lane (a NaN loses to a number).
    fn max(self, other: Self) -> Self;
    /// f64::min, lane by lane (a NaN loses to a number).
    fn min(self, other: Self) -> Self;
    /// `f` of every lane, one lane at a time (for the transcendental functions, which stay scalar).
    fn map_lanes(self, f: impl Fn(f64) -> f64) -> Self;
    /// `x` in the lanes where `x < self`, `self` in the others (a NaN `x` keeps `self`): one min
    /// instruction, where [`Real::min`]'s NaN rule costs three.
    fn lowered_to(self, x: Self) -> Self;
    /// `x` in the lanes where `x > self`, `self` in the others (a NaN `x` keeps `self`).
    fn raised_to(self, x: Self) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn select_nonzero(self, then: Self, otherwise: Self) -> Self {
        if self != 0.0 {
            then
        } else {
            otherwise
        }
    }
    #[inline(always)]
    fn select_not_positive_or(self, then: Self, otherwise: Self) -> Self {
        if self <= 0.0 {
            otherwise
        } else {
            then
        }
    }
    #[inline(always)]
    fn any_not_at_most_zero(self) -> bool {
        !(self <= 0.0)
    }
    #[inline(always)]
    fn max(self, other: Self) -> Self {
        f64::max(self, other)
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        f64::min(self, other)
    }
    #[inline(always)]
    fn map_lanes(self, f: impl Fn(f64) -> f64) -> Self {
        f(self)
    }
    #[inline(always)]
    fn lowered_to(self, x: Self) -> Self {
        if x < self {
            x
        } else {
            self
        }
    }
    #[inline(always)]
    fn raised_to(self, x: Self) -> Self {
        if x > self {
            x
        } else {
            self
        }
    }
}

/// W values of f64, one per agent; every operation acts lane by lane.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes<const W: usize>(pub [f64; W]);

impl<const W: usize> Lanes<W> {
    /// Lane l is `f(l)`.
    #[inline(always)]
    pub fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        Self(std::array::from_fn(f))
    }

    /// Lane l (read in place: taken by value, the W lanes were copied out first).
    #[inline(always)]
    pub fn lane(&self, l: usize) -> f64 {
        self.0[l]
    }
}

macro_rules! lane_op {
    ($op:ident, $method:ident, $assign:ident, $assign_method:ident, $sym:tt) => {
        impl<const W: usize> $op for Lanes<W> {
            type Output = Self;
            #[inline(always)]
            fn $method(mut self, other: Self) -> Self {
                self.$assign_method(other);
                self
            }
        }
        impl<const W: usize> $assign for Lanes<W> {
            #[inline(always)]
            fn $assign_method(&mut self, other: Self) {
                for l in 0..W {
                    self.0[l] $sym other.0[l];
                }
            }
        }
    };
}
lane_op!(Add, add, AddAssign, add_assign, +=);
lane_op!(Sub, sub, SubAssign, sub_assign, -=);
lane_op!(Mul, mul, MulAssign, mul_assign, *=);
lane_op!(Div, div, DivAssign, div_assign, /=);

impl<const W: usize> Neg for Lanes<W> {
    type Output = Self;
    #[inline(always)]
    fn neg(mut self) -> Self {
        for l in 0..W {
            self.0[l] = -self.0[l];
        }
        self
    }
}

impl<const W: usize> Zero for Lanes<W> {
    #[inline(always)]
    fn zero() -> Self {
        Self([0.0; W])
    }
    fn is_zero(&self) -> bool {
        self.0.iter().all(|x| *x == 0.0)
    }
}

impl<const W: usize> One for Lanes<W> {
    #[inline(always)]
    fn one() -> Self {
        Self([1.0; W])
    }
}

impl<const W: usize> Real for Lanes<W> {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Self([x; W])
    }
    #[inline(always)]
    fn sqrt(mut self) -> Self {
        for l in 0..W {
            self.0[l] = self.0[l].sqrt();
        }
        self
    }
    #[inline(always)]
    fn select_nonzero(self, mut then: Self, otherwise: Self) -> Self {
        for l in 0..W {
            if self.0[l] == 0.0 {
                then.0[l] = otherwise.0[l];
            }
        }
        then
    }
    #[inline(always)]
    fn select_not_positive_or(self, mut then: Self, otherwise: Self) -> Self {
        for l in 0..W {
            if self.0[l] <= 0.0 {
                then.0[l] = otherwise.0[l];
            }
        }
        then
    }
    #[inline(always)]
    fn any_not_at_most_zero(self) -> bool {
        let mut any = false;
        for l in 0..W {
            any |= !(self.0[l] <= 0.0);
        }
        any
    }
    #[inline(always)]
    fn max(mut self, other: Self) -> Self {
        for l in 0..W {
            self.0[l] = self.0[l].max(other.0[l]);
        }
        self
    }
    #[inline(always)]
    fn min(mut self, other: Self) -> Self {
        for l in 0..W {
            self.0[l] = self.0[l].min(other.0[l]);
        }
        self
    }
    #[inline(always)]
    fn map_lanes(mut self, f: impl Fn(f64) -> f64) -> Self {
        for l in 0..W {
            self.0[l] = f(self.0[l]);
        }
        self
    }
    #[inline(always)]
    fn lowered_to(mut self, x: Self) -> Self {
        for l in 0..W {
            self.0[l] = self.0[l].lowered_to(x.0[l]);
        }
        self
    }
    #[inline(always)]
    fn raised_to(mut self, x: Self) -> Self {
        for l in 0..W {
            self.0[l] = self.0[l].raised_to(x.0[l]);
        }
        self
    }
}

impl<const W: usize> Lanes<W> {
    /// 1 in the lanes where `self < other`, 0 in the others (a mask for [`Real::select_nonzero`];
    /// masks combine by multiplication).
    #[inline(always)]
    pub fn lt(self, other: Self) -> Self {
        Self::from_fn(|l| if self.0[l] < other.0[l] { 1.0 } else { 0.0 })
    }

    /// 1 in the lanes where `self <= other`, 0 in the others.
    #[inline(always)]
    pub fn le(self, other: Self) -> Self {
        Self::from_fn(|l| if self.0[l] <= other.0[l] { 1.0 } else { 0.0 })
    }

    /// Whether some lane is non-zero (`!= 0.0`: a NaN counts, -0 does not). The lanes' bits, shifted
    /// past the sign and or-ed together: a vector shift, or and test, where the comparisons per lane
    /// compiled to a chain of packs.
    #[inline(always)]
    pub fn any_nonzero(self) -> bool {
        let mut bits = 0u64;
        for l in 0..W {
            bits |= self.0[l].to_bits() << 1;
        }
        bits != 0
    }
}

/// M v for a matrix M that is block-diagonal in the region's plane of rotation: a 2 x 2 block on axes
/// 0, 1 and a diagonal on the rest, as every frame matrix of a region turning about z is (A, A', A'',
/// A^-1, and A A_ref^-1; see [`Frame`](crate::motion::Frame), whose `full` frames take [`full_mat_vec`]). (M v)_r = M_r0 v_0 + M_r1 v_1 for r < 2 and M_rr v_r beyond: in
/// 3-D 5 products and 2 sums, not 9 and 6. The entries left out are exact zeros, so this is the full
/// product (up to the sign of a zero result). In 2-D it is the full product written out: the
/// block form there, the same operations, made the compiler lay out the 2-D pass less well.
#[inline(always)]
pub fn plane_block_mat_vec<R: Real, const D: usize>(m: &SMatrix<R, D, D>, v: &SVector<R, D>) -> SVector<R, D> {
    if D == 2 {
        return full_mat_vec(m, v);
    }
    from_fn(|r, _| if r < 2 { m[(r, 0)] * v[0] + m[(r, 1)] * v[1] } else { m[(r, r)] * v[r] })
}

/// M^T v for M as in [`plane_block_mat_vec`], in its order.
#[inline(always)]
pub fn plane_block_mat_t_vec<R: Real, const D: usize>(m: &SMatrix<R, D, D>, v: &SVector<R, D>) -> SVector<R, D> {
    if D == 2 {
        return full_mat_t_vec(m, v);
    }
    from_fn(|r, _| if r < 2 { m[(0, r)] * v[0] + m[(1, r)] * v[1] } else { m[(r, r)] * v[r] })
}

/// M^T v, in the order of [`full_mat_vec`].
#[inline(always)]
pub fn full_mat_t_vec<R: Real, const D: usize>(m: &SMatrix<R, D, D>, v: &SVector<R, D>) -> SVector<R, D> {
    from_fn(|r, _| {
        let mut sum = m[(0, r)] * v[0];
        for c in 1..D {
            sum += m[(c, r)] * v[c];
        }
        sum
    })
}

/// M v, summed over columns in order: (M v)_r = ((M_r0 v_0 + M_r1 v_1) + ...). Written out because
/// nalgebra's generic product calls an out-of-line kernel for a non-primitive scalar.
#[inline(always)]
pub fn full_mat_vec<R: Real, const D: usize>(m: &SMatrix<R, D, D>, v: &SVector<R, D>) -> SVector<R, D> {
    from_fn(|r, _| {
        let mut sum = m[(r, 0)] * v[0];
        for c in 1..D {
            sum += m[(r, c)] * v[c];
        }
        sum
    })
}

/// u . v = ((u_0 v_0 + u_1 v_1) + ...).
#[inline(always)]
pub fn dot<R: Real, const D: usize>(u: &SVector<R, D>, v: &SVector<R, D>) -> R {
    let mut sum = u[0] * v[0];
    for k in 1..D {
        sum += u[k] * v[k];
    }
    sum
}

/// The matrix whose entry (r, c) is `f(r, c)`, built as an array and always inlined: nalgebra's
/// `from_fn` was left out of line for 3 x 3 lanes, and a call out of an AVX-512 pass into it runs its
/// body in baseline instructions with every matrix passed through memory.
#[inline(always)]
pub fn from_fn<R: Real, const ROWS: usize, const COLS: usize>(
    mut f: impl FnMut(usize, usize) -> R,
) -> SMatrix<R, ROWS, COLS> {
    let mut m = [[R::zero(); ROWS]; COLS];
    for (c, column) in m.iter_mut().enumerate() {
        for (r, entry) in column.iter_mut().enumerate() {
            *entry = f(r, c);
        }
    }
    SMatrix::from_array_storage(nalgebra::ArrayStorage(m))
}

/// y + a h entry by entry (the same operations as nalgebra's `y + a * h`), always inlined: a pass
/// that left nalgebra's `+` and `*` out of line ran them in baseline instructions.
#[inline(always)]
pub fn add_scaled<R: Real, const ROWS: usize, const COLS: usize>(
    y: &SMatrix<R, ROWS, COLS>,
    a: &SMatrix<R, ROWS, COLS>,
    h: R,
) -> SMatrix<R, ROWS, COLS> {
    from_fn(|r, c| y[(r, c)] + a[(r, c)] * h)
}

/// The zero matrix, built as an array: nalgebra's `zeros()` fills it through an iterator over a
/// repeated element, which for a lane type stores and reloads that element at an unaligned address
/// (a store-forwarding stall per construction).
#[inline(always)]
pub fn zeros<R: Real, const ROWS: usize, const COLS: usize>() -> SMatrix<R, ROWS, COLS> {
    SMatrix::from_array_storage(nalgebra::ArrayStorage([[R::zero(); ROWS]; COLS]))
}

/// The vector whose lane l is `column(l)`.
#[inline(always)]
pub fn gather<const W: usize, const D: usize>(column: impl Fn(usize) -> SVector<f64, D>) -> SVector<Lanes<W>, D> {
    let columns: [SVector<f64, D>; W] = std::array::from_fn(column);
    from_fn(|r, _| Lanes::from_fn(|l| columns[l][r]))
}

/// The vector whose lane l is `records[l]`: a run of W records (a block's own T or T', which sit side
/// by side) turned into lane form. With `AVX` (only where the engine runs an AVX2 or AVX-512 path) the
/// 2-D and 3-D runs of eight are transposed in whole registers ([`x86::transposed_run`]); elsewhere, and
/// without it, value by value (which the compiler loads one value at a time, parks on the stack and
/// copies again). The same values either way.
#[inline(always)]
pub fn gather_run<const AVX: bool, const W: usize, const D: usize>(
    records: &[SVector<f64, D>; W],
) -> SVector<Lanes<W>, D> {
    #[cfg(target_arch = "x86_64")]
    if AVX && W == 8 && (D == 2 || D == 3) {
        // SAFETY: the engine sets AVX only on the paths `cpu_path` chose because the CPU has AVX2.
        return unsafe { x86::transposed_run(records) };
    }
    from_fn(|r, _| Lanes::from_fn(|l| records[l][r]))
}

/// Writes lane l of `v` to `records[l]`: the inverse of [`gather_run`], for a block's next T and T',
/// which the next stage's pair loops read as records. With `AVX` (the AVX2 and AVX-512 paths) the 2-D
/// and 3-D runs of eight are transposed back in whole registers and stored 256 bits at a time
/// ([`x86::store_transposed_run`]); elsewhere value by value (which the compiler does as one 64-bit
/// load and store per value). The same bits either way.
#[inline(always)]
pub fn scatter_run<const AVX: bool, const W: usize, const D: usize>(
    v: &SVector<Lanes<W>, D>,
    records: &mut [SVector<f64, D>; W],
) {
    #[cfg(target_arch = "x86_64")]
    if AVX && W == 8 && (D == 2 || D == 3) {
        // SAFETY: as in `gather_run`.
        return unsafe { x86::store_transposed_run(v, records) };
    }
    for (l, record) in records.iter_mut().enumerate() {
        *record = lane_of(v, l);
    }
}

/// `*value`, read by a load of its own, which the compiler may not merge with the loads beside it.
/// The pair loops read the neighbours' T, T' this way on the AVX-512 path: there the compiler turns
/// the eight lanes' loads of a component into one `vgatherqpd`, which on CPUs with slow gathers
/// (AMD's) costs more than eight plain loads. On AVX2 the compiler's own loads are the better ones, so
/// only the AVX-512 path uses these. The same value either way.
#[inline(always)]
pub fn load_alone(value: &f64) -> f64 {
    // SAFETY: `value` is a valid, aligned reference; a volatile read of it is a plain load.
    unsafe { std::ptr::read_volatile(value) }
}

/// Asks the CPU to bring the cache lines of `count` values of `values` from index `from` on into
/// its caches: a hint, which never faults (an index past the end is allowed: the addresses are only
/// computed, never read) and changes no result.
#[inline(always)]
pub fn prefetch<T>(values: &[T], from: usize, count: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        // Every 64-byte line the values touch, from the one their first byte is in.
        let start = values.as_ptr().wrapping_add(from) as *const i8;
        let skew = start as usize % 64;
        let (first_line, bytes) = (start.wrapping_sub(skew), skew + count * std::mem::size_of::<T>());
        let mut line = 0;
        while line < bytes {
            // SAFETY: a prefetch does not access memory; any address is allowed.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(first_line.wrapping_add(line)) };
            line += 64;
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (values, from, count);
}

/// Lane l of a vector.
#[inline(always)]
pub fn lane_of<const W: usize, const D: usize>(v: &SVector<Lanes<W>, D>, l: usize) -> SVector<f64, D> {
    from_fn(|r, _| v[r].0[l])
}

/// A set of CPU instructions the engine's lanes can run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CpuPath {
    /// No lanes: every agent through the `f64` law (the reference the others are tested against)
    Scalar,
    /// The engine's 8 lanes in the baseline x86-64 (SSE2) or target instructions: 4 registers a value
    Baseline,
    /// The 8 lanes in AVX2 registers: 2 a value
    Avx2,
    /// The 8 lanes in AVX-512 registers: 1 a value
    Avx512,
}

impl CpuPath {
    /// Every path, in order of preference from last to first.
    pub const ALL: [CpuPath; 4] = [CpuPath::Scalar, CpuPath::Baseline, CpuPath::Avx2, CpuPath::Avx512];

    /// The name Python uses.
    pub fn name(self) -> &'static str {
        match self {
            Self::Scalar => "scalar",
            Self::Baseline => "baseline",
            Self::Avx2 => "avx2",
            Self::Avx512 => "avx512",
        }
    }

    /// Whether this CPU can run the path (checked at run time, so one build runs everywhere).
    pub fn available(self) -> bool {
        match self {
            Self::Scalar | Self::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Self::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            // (Every AVX-512 CPU has AVX2; the lanes' transposes rely on it.)
            Self::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx2")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Self::Avx2 | Self::Avx512 => false,
        }
    }

    /// The fastest path this CPU can run.
    pub fn best() -> Self {
        *Self::ALL.iter().rev().find(|p| p.available()).expect("the scalar path is always available")
    }

    /// The path called `name` (whether this CPU can run it is [`set_cpu_path`]'s to check).
    pub fn from_name(name: &str) -> crate::Result<Self> {
        Self::ALL.iter().copied().find(|p| p.name() == name).ok_or_else(|| {
            let known: Vec<&str> = Self::ALL.iter().map(|p| p.name()).collect();
            crate::Error::invalid("cpu_path", format!("one of {known:?}"), format!("{name:?}"))
        })
    }
}

/// 0: not chosen yet (the best path); otherwise 1 + the index in [`CpuPath::ALL`].
static CHOSEN: AtomicU8 = AtomicU8::new(0);

/// The path the engine uses: [`CpuPath::best`] unless [`set_cpu_path`] chose another.
pub fn cpu_path() -> CpuPath {
    match CHOSEN.load(Ordering::Relaxed) {
        0 => CpuPath::best(),
        k => CpuPath::ALL[k as usize - 1],
    }
}

/// Makes the engine use `path` from now on (for comparisons and benchmarks; results do not depend
/// on it). Refuses a path this CPU cannot run.
pub fn set_cpu_path(path: CpuPath) -> crate::Result<()> {
    if !path.available() {
        return Err(crate::Error::invalid("cpu_path", "a path this CPU has", format!("{:?}", path.name())));
    }
    let k = CpuPath::ALL.iter().position(|p| *p == path).expect("a listed path");
    CHOSEN.store(k as u8 + 1, Ordering::Relaxed);
    Ok(())
}

/// The AVX2 transposes of [`gather_run`].
#[cfg(target_arch = "x86_64")]
pub mod x86 {
    use super::Lanes;
    use nalgebra::SVector;
    use std::arch::x86_64::*;

    /// Eight records of D = 2 or 3 values, side by side, as D lanes of eight, four records at a time.
    /// D = 3: three 256-bit loads [x0 y0 z0 x1], [y1 z1 x2 y2], [z2 x3 y3 z3]; their 128-bit halves
    /// paired as [x0 y0 | x2 y2], [z0 x1 | z2 x3], [y1 z1 | y3 z3]; then each coordinate taken from
    /// two of those, lane by lane. D = 2: [x0 y0 x1 y1] and [x2 y2 x3 y3] unpacked into
    /// [x0 x2 x1 x3] and [y0 y2 y1 y3], whose middle lanes are then swapped.
    ///
    /// # Safety
    /// The CPU must have AVX2. W must be 8 and D 2 or 3 (anything else panics).
    #[target_feature(enable = "avx2")]
    #[inline]
    pub unsafe fn transposed_run<const W: usize, const D: usize>(
        records: &[SVector<f64, D>; W],
    ) -> SVector<Lanes<W>, D> {
        assert!(W == 8 && (D == 2 || D == 3));
        // An SVector<f64, D> is D contiguous f64 (nalgebra's Matrix is repr(C) around an array), so
        // the W records are W D contiguous f64.
        const { assert!(std::mem::size_of::<SVector<f64, D>>() == 8 * D) };
        let p = records.as_ptr() as *const f64;
        let mut out: SVector<Lanes<W>, D> = super::zeros();
        for half in 0..2 {
            // SAFETY (every load and store): records 4 half .. 4 half + 4 are the 4 D f64 from
            // p + 4 D half, and lanes 4 half .. 4 half + 4 of each out[r] are 4 f64 of its 8.
            let at = p.add(4 * D * half);
            let coordinates: [__m256d; 3] = if D == 3 {
                let (a, b, c) = (_mm256_loadu_pd(at), _mm256_loadu_pd(at.add(4)), _mm256_loadu_pd(at.add(8)));
                let xy = _mm256_permute2f128_pd(a, b, 0x30);
                let zx = _mm256_permute2f128_pd(a, c, 0x21);
                let yz = _mm256_permute2f128_pd(b, c, 0x30);
                [
                    _mm256_shuffle_pd(xy, zx, 0b1010),
                    _mm256_shuffle_pd(xy, yz, 0b0101),
                    _mm256_shuffle_pd(zx, yz, 0b1010),
                ]
            } else {
                let (a, b) = (_mm256_loadu_pd(at), _mm256_loadu_pd(at.add(4)));
                let (x, y) = (_mm256_unpacklo_pd(a, b), _mm256_unpackhi_pd(a, b));
                // The third entry only fills the array: D = 2 stores the first two.
                [_mm256_permute4x64_pd(x, 0b11_01_10_00), _mm256_permute4x64_pd(y, 0b11_01_10_00), x]
            };
            for (r, &v) in coordinates.iter().enumerate().take(D) {
                _mm256_storeu_pd(out[r].0.as_mut_ptr().add(4 * half), v);
            }
        }
        out
    }

    /// The inverse of [`transposed_run`]: D lanes of eight written out as eight records side by side,
    /// four records at a time. D = 3: from X = [x0 x1 x2 x3], Y and Z, the pairs [x0 y0 | x2 y2] =
    /// unpacklo(X, Y), [z0 x1 | z2 x3] (a shuffle of Z and X) and [y1 z1 | y3 z3] = unpackhi(Y, Z),
    /// whose 128-bit halves are the records' 256-bit runs [x0 y0 z0 x1], [y1 z1 x2 y2] and
    /// [z2 x3 y3 z3]. D = 2: [x0 y0 | x2 y2] and [x1 y1 | x3 y3] by unpacking, their halves paired
    /// into [x0 y0 x1 y1] and [x2 y2 x3 y3].
    ///
    /// # Safety
    /// The CPU must have AVX2. W must be 8 and D 2 or 3 (anything else panics).
    #[target_feature(enable = "avx2")]
    #[inline]
    pub unsafe fn store_transposed_run<const W: usize, const D: usize>(
        v: &SVector<Lanes<W>, D>,
        records: &mut [SVector<f64, D>; W],
    ) {
        assert!(W == 8 && (D == 2 || D == 3));
        const { assert!(std::mem::size_of::<SVector<f64, D>>() == 8 * D) };
        let p = records.as_mut_ptr() as *mut f64;
        for half in 0..2 {
            // SAFETY (every load and store): as in `transposed_run`, the other way round.
            let lanes = |r: usize| _mm256_loadu_pd(v[r].0.as_ptr().add(4 * half));
            let at = p.add(4 * D * half);
            if D == 3 {
                let (x, y, z) = (lanes(0), lanes(1), lanes(2));
                let xy = _mm256_unpacklo_pd(x, y);
                let zx = _mm256_shuffle_pd(z, x, 0b1010);
                let yz = _mm256_unpackhi_pd(y, z);
                _mm256_storeu_pd(at, _mm256_permute2f128_pd(xy, zx, 0x20));
                _mm256_storeu_pd(at.add(4), _mm256_permute2f128_pd(yz, xy, 0x30));
                _mm256_storeu_pd(at.add(8), _mm256_permute2f128_pd(zx, yz, 0x31));
            } else {
                let (x, y) = (lanes(0), lanes(1));
                let (low, high) = (_mm256_unpacklo_pd(x, y), _mm256_unpackhi_pd(x, y));
                _mm256_storeu_pd(at, _mm256_permute2f128_pd(low, high, 0x20));
                _mm256_storeu_pd(at.add(4), _mm256_permute2f128_pd(low, high, 0x31));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_of_records_in_lane_form_and_back_is_the_same_with_and_without_avx2() {
        fn case<const D: usize>() {
            // Distinct values, a negative zero and a NaN among them: a transpose moves bits.
            let records: [SVector<f64, D>; 8] = std::array::from_fn(|l| {
                SVector::from_fn(|r, _| match (l, r) {
                    (3, 1) => -0.0,
                    (6, 0) => f64::from_bits(0x7ff8_0000_0000_1234),
                    _ => (10 * l + r) as f64 + 0.25,
                })
            });
            let bits =
                |v: &SVector<Lanes<8>, D>| -> Vec<u64> { (0..D).flat_map(|r| v[r].0.map(f64::to_bits)).collect() };
            let portable = gather_run::<false, 8, D>(&records);
            for (l, record) in records.iter().enumerate() {
                for r in 0..D {
                    assert_eq!(portable[r].0[l].to_bits(), record[r].to_bits());
                }
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                assert_eq!(bits(&gather_run::<true, 8, D>(&records)), bits(&portable), "D = {D}");
            }
            // And back: lane form written out as records, portably and with AVX2, gives the records.
            let record_bits = |rs: &[SVector<f64, D>; 8]| -> Vec<u64> {
                rs.iter().flat_map(|r| r.iter().map(|x| x.to_bits()).collect::<Vec<_>>()).collect()
            };
            let mut written = [SVector::<f64, D>::repeat(7.0); 8];
            scatter_run::<false, 8, D>(&portable, &mut written);
            assert_eq!(record_bits(&written), record_bits(&records), "D = {D}");
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                let mut written = [SVector::<f64, D>::repeat(7.0); 8];
                scatter_run::<true, 8, D>(&portable, &mut written);
                assert_eq!(record_bits(&written), record_bits(&records), "D = {D}");
            }
        }
        case::<2>();
        case::<3>();
    }
}
