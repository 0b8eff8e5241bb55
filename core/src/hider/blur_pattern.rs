//! The joint pattern of a pixel's sample times and lens positions against its sample positions.
//!
//! A pixel's `m × m` samples sit one per position stratum (column `i`, row `j`). Dealing each
//! pixel's time strata and lens cells by independent permutations makes the joint (position,
//! time, lens) pattern only a Latin hypercube: every 1D projection is stratified, but a column of
//! position strata may take all its times from one half of the shutter, and a moving edge's
//! coverage (a function of `x − v·t`) then converges at the rate of unstratified samples.
//!
//! Here the square case's times are an orthogonal array of strength 2 (as in Jarosz et al. 2019,
//! "Orthogonal array sampling for Monte Carlo rendering"), built on the cyclic Latin square and
//! refined to every coordinate's fine strata in the manner of correlated multi-jittering:
//! - the time's coarse stratum (of `m`) is `a = πa((πc(i) + πr(j)) mod m)`: a Latin square, so
//!   every row and every column of position strata covers each coarse time stratum once;
//! - the time's fine stratum (of `m²`) is `a·m + πb(j)`: each coarse stratum holds one sample of
//!   every row, so the pixel's times are also stratified `m²` ways;
//!
//! Lens positions keep their per-pixel dealing (a permutation of the `m × m` lens cells,
//! independent of position and time): a lens pattern built the same way (lens-x cell from the
//! row, lens-y from the column, sub-strata from the time) made `DepthOfField/dof` noisier
//! (RMSE against its own 16×16 at 8×8: 0.0040 → 0.0062), so it was not kept.
//!
//! The permutations (the scramble) are a pixel's own, deterministic hashes of its coordinates
//! and the frame seed, so neighbouring buckets and farm workers compute the same pattern.
//! At one sample per pixel the same pattern spans a tile of pixels (each pixel one "stratum"),
//! scrambled per tile. Sample grids that are not square keep the Latin-hypercube dealing
//! (independent per-pixel permutations of time strata and lens cells).
//!
//! The scramble keeps every sample's time and lens position uniform on its own, whatever its
//! position stratum, so the pixel's estimate stays unbiased. Tying time to the sample's place
//! without one (time = the row-major sample index, as Aqsis 1.8's multi-jittered sampler does)
//! converges faster towards its own denser renders but to a different image: every pixel then
//! sees the shutter like a rolling shutter (docs/accuracy.md, session 19).

use super::mix64;

/// The per-pixel permutations' hash streams (apart from every other stream of the hider).
const STREAMS: [u64; PERMUTATIONS] = [
    0x4f41_5f43_4f4c_5331, // πc: columns
    0x4f41_5f52_4f57_5331, // πr: rows
    0x4f41_5f54_494d_4531, // πa: coarse time strata
    0x4f41_5f46_494e_4531, // πb: fine time offsets
];
const PERMUTATIONS: usize = 4;
/// Each permutation's place in [`OrthogonalPattern::perms`] (and [`STREAMS`]).
const COLS: usize = 0;
const ROWS: usize = 1;
const COARSE: usize = 2;
const FINE: usize = 3;

/// One sample's time stratum among the pattern's `m²` (its coarse stratum is `time / m`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Strata {
    pub time: u32,
}

/// Largest pattern edge: the hider's most strata per pixel along one axis.
const MAX_EDGE: usize = super::MAX_SAMPLES_PER_AXIS as usize;

/// The permutations of one pixel's `m × m` pattern; [`OrthogonalPattern::deal`] fills them for a
/// pixel, [`OrthogonalPattern::strata`] reads a sample's strata. Reused pixel after pixel (no
/// allocation at all).
#[derive(Debug)]
pub(super) struct OrthogonalPattern {
    m: usize,
    /// The streams' salts for the frame's seed.
    salts: [u64; PERMUTATIONS],
    /// The permutations, in [`STREAMS`] order (the first `m` entries of each).
    perms: [[u8; MAX_EDGE]; PERMUTATIONS],
}

impl Default for OrthogonalPattern {
    fn default() -> OrthogonalPattern {
        OrthogonalPattern { m: 1, salts: [0; PERMUTATIONS], perms: [[0; MAX_EDGE]; PERMUTATIONS] }
    }
}

impl OrthogonalPattern {
    /// Sets the pattern up for `m × m` samples per pixel (clamped to `1..=`[`MAX_EDGE`]) and
    /// the frame's `seed`.
    pub(super) fn set_up(&mut self, m: usize, seed: u32) {
        self.m = m.clamp(1, MAX_EDGE);
        self.salts = STREAMS.map(|s| mix64(s ^ u64::from(seed)));
    }
    /// Deals the permutations of the pixel (or tile) whose [`pixel_bits`] are `pixel`.
    pub(super) fn deal(&mut self, pixel: u64) {
        let m = self.m;
        for (perm, &salt) in self.perms.iter_mut().zip(&self.salts) {
            small_permutation(mix64(pixel ^ salt), &mut perm[..m]);
        }
    }
    /// The strata of the sample in position stratum column `i`, row `j` (both below `m`) of the
    /// pixel last dealt.
    #[inline]
    pub(super) fn strata(&self, i: usize, j: usize) -> Strata {
        let m = self.m;
        let p = |which: usize, k: usize| usize::from(self.perms[which][k % MAX_EDGE]);
        // The Latin square's sum mod m, without a division (both terms are below m).
        let sum = p(COLS, i) + p(ROWS, j);
        let a = p(COARSE, if sum >= m { sum - m } else { sum });
        Strata { time: (a * m + p(FINE, j)) as u32 }
    }
}

/// A permutation of `0..out.len()` (at most 256 entries) by Fisher-Yates, each draw taken from
/// the hash `h` as the integer part of `h · (i + 1)` read as a 64-bit fraction (Lemire's
/// multiply-shift; the fraction left over drives the next draw), re-mixed once the draws have
/// used 32 of its bits: a 4×4 pixel's permutations cost one hash each, not one per entry.
#[inline]
fn small_permutation(mut h: u64, out: &mut [u8]) {
    for (i, v) in out.iter_mut().enumerate() {
        *v = i as u8;
    }
    let mut used = 1u64;
    for i in (1..out.len()).rev() {
        let d = i as u64 + 1;
        if used.saturating_mul(d) > 1 << 32 {
            h = mix64(h.wrapping_add(0x9e37_79b9_7f4a_7c15));
            used = 1;
        }
        used *= d;
        let product = u128::from(h) * u128::from(d);
        h = product as u64;
        out.swap(i, ((product >> 64) as usize).min(i));
    }
}

/// A pixel's coordinates as the hashes take them (folded to 32 bits each).
#[inline]
pub(super) fn pixel_bits(px: i64, py: i64) -> u64 {
    (px as u32 as u64) | ((py as u32 as u64) << 32)
}

/// A deterministic permutation of `0..out.len()` for one pixel and stream (Fisher-Yates driven
/// by a hash chain from the pixel's bits and the stream's salt), without a 64-bit division per
/// element: each `h % (i + 1)` is [`fast_rem`] with `magic[i]` ([`rem_magic`] of `i + 1`).
#[inline]
pub(super) fn permutation_fast(pixel: u64, salt: u64, magic: &[u128], out: &mut [u32]) {
    for (i, v) in out.iter_mut().enumerate() {
        *v = i as u32;
    }
    let mut h = mix64(pixel ^ salt);
    for i in (1..out.len()).rev() {
        h = mix64(h.wrapping_add(0x9e37_79b9_7f4a_7c15));
        let m = magic.get(i).copied().unwrap_or(1);
        let j = fast_rem(h, m, i as u64 + 1) as usize;
        out.swap(i, j.min(i));
    }
}

/// The constant [`fast_rem`] needs for divisor `d` (≥ 1; for 1 it wraps to 0, which gives 0).
pub(super) fn rem_magic(d: u64) -> u128 {
    (u128::MAX / u128::from(d.max(1))).wrapping_add(1)
}

/// `h % d` from `m = rem_magic(d)` by Lemire, Kaser and Kurz's direct remainder ("Faster
/// Remainder by Direct Computation", 2019): exact for every 64-bit `h` and divisor, with three
/// multiplications instead of a division (128 fraction bits cover 64-bit numerators).
#[inline(always)]
pub(super) fn fast_rem(h: u64, m: u128, d: u64) -> u64 {
    let low = m.wrapping_mul(u128::from(h));
    let (lo, hi) = (u128::from(low as u64), low >> 64);
    ((hi * u128::from(d) + ((lo * u128::from(d)) >> 64)) >> 64) as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pattern(m: usize, seed: u32, pixel: u64) -> OrthogonalPattern {
        let mut p = OrthogonalPattern::default();
        p.set_up(m, seed);
        p.deal(pixel);
        p
    }

    /// Every `(i, j)` of an `m × m` pixel, as `(i, j, strata)`.
    fn all(p: &OrthogonalPattern, m: usize) -> Vec<(usize, usize, Strata)> {
        (0..m * m).map(|s| (s % m, s / m, p.strata(s % m, s / m))).collect()
    }

    #[test]
    fn small_permutations_are_permutations_and_vary() {
        let mut seen = std::collections::HashSet::new();
        for h in 0..2000u64 {
            let mut p = [0u8; 64];
            small_permutation(mix64(h), &mut p);
            assert!(is_permutation(p.iter().map(|&v| u32::from(v)).collect()));
            let mut q = [0u8; 4];
            small_permutation(mix64(h), &mut q);
            seen.insert(q);
        }
        assert_eq!(seen.len(), 24, "every permutation of four turns up");
    }

    /// True when the values are `0..len` in some order.
    fn is_permutation(mut v: Vec<u32>) -> bool {
        v.sort_unstable();
        v.iter().enumerate().all(|(k, &x)| x as usize == k)
    }

    proptest! {
        /// Each row and each column of position strata covers each coarse time stratum once,
        /// and the pixel's times are stratified `m²` ways.
        #[test]
        fn rows_and_columns_cover_each_coarse_time_stratum_once(m in 1usize..=64, px in -5000i64..5000, py in -5000i64..5000, seed in any::<u32>()) {
            let p = pattern(m, seed, pixel_bits(px, py));
            let s = all(&p, m);
            for k in 0..m {
                let col: Vec<_> = s.iter().filter(|e| e.0 == k).map(|e| e.2.time / m as u32).collect();
                let row: Vec<_> = s.iter().filter(|e| e.1 == k).map(|e| e.2.time / m as u32).collect();
                prop_assert!(is_permutation(col), "column {k}");
                prop_assert!(is_permutation(row), "row {k}");
            }
            prop_assert!(is_permutation(s.iter().map(|e| e.2.time).collect()));
        }
    }

    #[test]
    fn the_pattern_is_a_pure_function_of_pixel_and_seed() {
        let (a, b) = (pattern(4, 7, 12345), pattern(4, 7, 12345));
        assert_eq!(all(&a, 4), all(&b, 4));
        assert_ne!(all(&a, 4), all(&pattern(4, 7, 12346), 4));
        assert_ne!(all(&a, 4), all(&pattern(4, 8, 12345), 4));
        // Dealing another pixel in between changes nothing.
        let mut c = pattern(4, 7, 999);
        c.deal(12345);
        assert_eq!(all(&a, 4), all(&c, 4));
    }

    /// A deterministic permutation of `0..out.len()` for one pixel and stream (Fisher-Yates driven
    /// by a hash chain).
    fn permutation(px: i64, py: i64, seed: u32, stream: u64, out: &mut [u32]) {
        permutation_salted(pixel_bits(px, py), mix64(stream ^ u64::from(seed)), out);
    }

    /// [`permutation`] from the pixel's bits and the stream's salt `mix64(stream ^ seed)`, which a
    /// bucket computes once.
    fn permutation_salted(pixel: u64, salt: u64, out: &mut [u32]) {
        for (i, v) in out.iter_mut().enumerate() {
            *v = i as u32;
        }
        let mut h = mix64(pixel ^ salt);
        for i in (1..out.len()).rev() {
            h = mix64(h.wrapping_add(0x9e37_79b9_7f4a_7c15));
            let j = (h % (i as u64 + 1)) as usize;
            out.swap(i, j);
        }
    }

    #[test]
    fn permutations_are_permutations_and_differ_by_pixel() {
        let mut a = vec![0; 16];
        let mut b = vec![0; 16];
        permutation(3, 4, 7, STREAMS[0], &mut a);
        permutation(4, 3, 7, STREAMS[0], &mut b);
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..16).collect::<Vec<_>>());
        assert_ne!(a, b);
    }

    #[test]
    fn the_fast_remainder_is_the_remainder() {
        let mut h = 0x1234_5678_9abc_def0u64;
        for d in (1..=4096u64).chain([u64::from(u32::MAX), u64::MAX / 3, u64::MAX]) {
            let m = rem_magic(d);
            for v in [0, 1, d - 1, d, d.wrapping_add(1), u64::MAX, u64::MAX - 1] {
                assert_eq!(fast_rem(v, m, d), v % d, "{v} % {d}");
            }
            for _ in 0..64 {
                h = mix64(h.wrapping_add(0x9e37_79b9_7f4a_7c15));
                assert_eq!(fast_rem(h, m, d), h % d, "{h} % {d}");
            }
        }
        // So the per-bucket permutations are the ones defined with `%`.
        let magic: Vec<u128> = (0..64).map(|i| rem_magic(i + 1)).collect();
        for pixel in [0u64, 7, 1 << 40, u64::MAX] {
            let (mut a, mut b) = (vec![0; 64], vec![0; 64]);
            permutation_salted(pixel, 99, &mut a);
            permutation_fast(pixel, 99, &magic, &mut b);
            assert_eq!(a, b);
        }
    }
}
