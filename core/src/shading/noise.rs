//! The shading language's `noise`, `pnoise` and `cellnoise`, bit-for-bit the same on every
//! machine, with `noise` giving the values Aqsis gives.
//!
//! Everything here uses only IEEE `+ - * /`, comparisons, min/max, `f32`↔`i32` casts and
//! wrapping 32-bit integer arithmetic, all of which are exactly specified, so a given input gives
//! the same bits on every platform and optimisation level (Rust does not fuse `a * b + c` into an
//! FMA on its own). There is no table to build at run time (Perlin's permutation is a constant)
//! and no libm call (even `floor` is done with the truncating cast).
//!
//! # Gradient noise (`noise`, `pnoise`)
//!
//! Perlin's improved gradient noise ("Improving Noise", SIGGRAPH 2002), laid out as Stefan
//! Gustavson's noise1234 lays it out for 1 to 4 dimensions: the values Aqsis 1.8 gives, so that
//! noise-driven shaders (the suites' `dented`, `pinkGranite`, `DPBlueMarble`, …) draw the same
//! patterns as the reference renderer. For an input split into lattice cell `i = floor(x)` (per
//! axis) and offset `f = x − i`, each corner of the cell gets a gradient chosen by the hash
//! `P[x + P[y + P[z + P[t]]]]` of its lattice coordinates (indices mod 256) in Perlin's
//! permutation [`PERLIN_PERMUTATION`]; the raw value is the multilinear interpolation, with
//! weights `fade(f) = f³(f(6f − 15) + 10)`, of each corner's gradient dotted with its offset. It
//! is scaled by Gustavson's factor to about [−1, 1], clamped to [−1, 1] (a guard only), and
//! returned as `0.5 + 0.5·n`: **values lie in [0, 1], are exactly 0.5 at every lattice point, and
//! average 0.5.** The lattice repeats every 256 units along each axis.
//!
//! | dims | gradients (by the hash's low bits)                          | scale |
//! |------|-------------------------------------------------------------|-------|
//! | 1    | ±1 … ±8: size from bits 0–2, sign from bit 3                | 0.188 |
//! | 2    | (±1, ±2) and (±2, ±1): bit 2 picks which, bits 0–1 the signs | 0.507 |
//! | 3    | Perlin's 12 cube edges, 4 of them twice (`h & 15`)          | 0.936 |
//! | 4    | the 32 edges of the 4-cube (`h & 31`)                       | 0.87  |
//!
//! Triple-valued (point/vector/colour) noise reads the same field at three places: the input,
//! and the input moved by (19.34, 7.66, 3.23, 2.77) and by (5.47, 17.85, 11.04, 13.19) (x, y, z,
//! t), as Aqsis does, so its first channel equals the float-valued noise at the same input.
//! `noise_matches_aqsis_at_measured_points` pins values measured with Aqsis 1.8.4's own library.
//!
//! # Hash of cellnoise
//!
//! [`mix`] is Chris Wellons' `lowbias32` avalanche (`x ^= x>>16; x *= 0x7feb352d; x ^= x>>15;
//! x *= 0x846ca68b; x ^= x>>16`, wrapping). A lattice point `(i0, i1, …)` (the coordinates
//! reinterpreted as `u32`) hashes to `mix(CELL_SEED ^ (i0·K[0] + i1·K[1] + …))` in wrapping `u32`
//! arithmetic, with the odd multipliers [`LATTICE_K`]. Aqsis's cellnoise reads a table of random
//! numbers of its own, which is not reproduced: cellnoise patterns differ from its.
//!
//! # Periodic noise (`pnoise`)
//!
//! RISpec 3.2: `pnoise(v, period)` and friends tile with the given period in each dimension.
//! Periods are rounded to the nearest integer (`floor(p + 0.5)`, as Aqsis does); a rounded period
//! below 1 (so any period below 0.5, and NaN) makes that dimension non-periodic. Lattice
//! coordinates are reduced modulo the period before hashing, so `pnoise(x + k·p, p)` equals
//! `pnoise(x, p)` up to the rounding of `x + k·p` itself (exactly, when that sum is exact).
//!
//! # Cellnoise
//!
//! `cellnoise` is constant on each unit cell `[i, i+1)`: the cell's hash `h` (seed
//! [`CELL_SEED`]) gives channel `k` as `(mix(h + k·0x9E3779B9) >> 8) / 2²⁴`, a value in [0, 1)
//! on a 2⁻²⁴ grid; the float form is channel 0.
//!
//! # Odd inputs
//!
//! Nothing here panics. Coordinates are first clamped to ±2147483520 (the largest float below
//! 2³¹), so beyond that every input lies on the edge lattice point: gradient noise is 0.5 and
//! cellnoise constant out there, infinities included. NaN gives NaN from gradient noise and, since
//! its cell is cell 0, a finite value from cellnoise.

/// Seed of the cellnoise lattice hash.
pub const CELL_SEED: u32 = 0x6A09_E667;
/// The per-axis multipliers of the cellnoise lattice hash (x, y, z, t).
pub const LATTICE_K: [u32; 4] = [0x8DA6_B343, 0xD816_3841, 0xCB1A_B31F, 0x1656_67B1];

/// Ken Perlin's permutation of 0..=255 from the reference implementation of "Improving Noise"
/// (SIGGRAPH 2002), which Aqsis's and many other renderers' noise index.
pub const PERLIN_PERMUTATION: [u8; 256] = [
    151, 160, 137, 91, 90, 15, 131, 13, 201, 95, 96, 53, 194, 233, 7, 225, 140, 36, 103, 30, 69, 142, 8, 99, 37, 240, 21, 10, 23, 190, 6, 148, 247, 120, 234, 75, 0, 26, 197, 62,
    94, 252, 219, 203, 117, 35, 11, 32, 57, 177, 33, 88, 237, 149, 56, 87, 174, 20, 125, 136, 171, 168, 68, 175, 74, 165, 71, 134, 139, 48, 27, 166, 77, 146, 158, 231, 83, 111,
    229, 122, 60, 211, 133, 230, 220, 105, 92, 41, 55, 46, 245, 40, 244, 102, 143, 54, 65, 25, 63, 161, 1, 216, 80, 73, 209, 76, 132, 187, 208, 89, 18, 169, 200, 196, 135, 130,
    116, 188, 159, 86, 164, 100, 109, 198, 173, 186, 3, 64, 52, 217, 226, 250, 124, 123, 5, 202, 38, 147, 118, 126, 255, 82, 85, 212, 207, 206, 59, 227, 47, 16, 58, 17, 182, 189,
    28, 42, 223, 183, 170, 213, 119, 248, 152, 2, 44, 154, 163, 70, 221, 153, 101, 155, 167, 43, 172, 9, 129, 22, 39, 253, 19, 98, 108, 110, 79, 113, 224, 232, 178, 185, 112, 104,
    218, 246, 97, 228, 251, 34, 242, 193, 238, 210, 144, 12, 191, 179, 162, 241, 81, 51, 145, 235, 249, 14, 239, 107, 49, 192, 214, 31, 181, 199, 106, 157, 184, 84, 204, 176, 115,
    121, 50, 45, 127, 4, 150, 254, 138, 236, 205, 93, 222, 114, 67, 29, 24, 72, 243, 141, 128, 195, 78, 66, 215, 61, 156, 180,
];

/// Scale of the raw 1-D, 2-D, 3-D and 4-D sums into about [−1, 1] (Gustavson's factors).
const SCALE1: f32 = 0.188;
const SCALE2: f32 = 0.507;
const SCALE3: f32 = 0.936;
const SCALE4: f32 = 0.87;

/// Where the second and third channels of triple-valued noise are read: the same field at these
/// offsets (x, y, z, t), as Aqsis reads them.
const CHANNEL_OFFSETS: [[f32; 4]; 3] = [[0.0; 4], [19.34, 7.66, 3.23, 2.77], [5.47, 17.85, 11.04, 13.19]];

/// The 32-bit avalanche hash of the cellnoise lattice (Wellons' `lowbias32`).
#[inline(always)]
pub const fn mix(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// A lattice coordinate's term in the cellnoise hash sum.
#[inline(always)]
fn term(i: i32, axis: usize) -> u32 {
    (i as u32).wrapping_mul(LATTICE_K[axis])
}

/// The cellnoise hash of a lattice point from its summed terms.
#[inline(always)]
fn hash(seed: u32, sum: u32) -> u32 {
    mix(seed ^ sum)
}

/// The permutation at a lattice coordinate plus an earlier hash (the table repeats every 256).
#[inline(always)]
fn perm(i: i32, inner: u32) -> u32 {
    u32::from(PERLIN_PERMUTATION[((i as u32).wrapping_add(inner) & 255) as usize])
}

#[inline(always)]
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline(always)]
fn lerp(t: f32, a: f32, b: f32) -> f32 {
    a + t * (b - a)
}

/// Splits a coordinate into its lattice cell and offset in the cell (NaN: cell 0, offset NaN).
#[inline(always)]
fn split(x: f32) -> (i32, f32) {
    // Clamped so the truncation cannot saturate and i - 1 cannot overflow; floats this large are
    // integers, so their offset is 0 either way.
    let x = x.clamp(-2_147_483_520.0, 2_147_483_520.0);
    let t = x as i32;
    // Truncation rounds negative non-integers up; step down to the floor. t as f32 is exact: below
    // 2^24 every integer is a float, above it x is itself an integer.
    let i = t - ((t as f32) > x) as i32;
    (i, x - i as f32)
}

/// The lattice coordinates of a cell's two corners along one axis, reduced modulo `period` when it
/// is positive.
#[inline(always)]
fn corners(i: i32, period: i32) -> (i32, i32) {
    if period > 0 {
        let a = i.rem_euclid(period);
        // a < period <= i32::MAX, so a + 1 does not overflow.
        let b = if a + 1 == period { 0 } else { a + 1 };
        (a, b)
    } else {
        (i, i.wrapping_add(1))
    }
}

/// An RSL period as the integer period of the lattice: rounded to nearest, 0 (non-periodic) when
/// that is below 1 or NaN.
#[inline(always)]
fn int_period(p: f32) -> i32 {
    let r = split(p + 0.5).0;
    if r >= 1 { r } else { 0 }
}

#[inline(always)]
fn finish(n: f32, scale: f32) -> f32 {
    // clamp is only a guard against rounding past the bound; it passes NaN through.
    0.5 + 0.5 * (n * scale).clamp(-1.0, 1.0)
}

/// 1-D gradients ±1…±8: bits 0–2 the size, bit 3 the sign.
#[inline(always)]
fn grad1(h: u32, x: f32) -> f32 {
    let g = ((h & 7) + 1) as f32;
    if h & 8 == 0 { g * x } else { -g * x }
}

/// 2-D gradients (±1, ±2) and (±2, ±1): bit 2 swaps the axes, bits 0–1 the signs.
#[inline(always)]
fn grad2(h: u32, x: f32, y: f32) -> f32 {
    let (u, v) = if h & 7 < 4 { (x, y) } else { (y, x) };
    (if h & 1 == 0 { u } else { -u }) + (if h & 2 == 0 { 2.0 * v } else { -2.0 * v })
}

/// 3-D gradients: Perlin's 12 cube edges, 4 of them twice, by the low 4 bits.
#[inline(always)]
fn grad3(h: u32, x: f32, y: f32, z: f32) -> f32 {
    let h = h & 15;
    let u = if h < 8 { x } else { y };
    let v = if h < 4 {
        y
    } else if h == 12 || h == 14 {
        x
    } else {
        z
    };
    (if h & 1 == 0 { u } else { -u }) + (if h & 2 == 0 { v } else { -v })
}

/// 4-D gradients: the 32 edges of the 4-cube (one coordinate 0, the others ±1), by the low 5 bits.
#[inline(always)]
fn grad4(h: u32, x: f32, y: f32, z: f32, t: f32) -> f32 {
    let h = h & 31;
    let u = if h < 24 { x } else { y };
    let v = if h < 16 { y } else { z };
    let w = if h < 8 { z } else { t };
    (if h & 1 == 0 { u } else { -u }) + (if h & 2 == 0 { v } else { -v }) + (if h & 4 == 0 { w } else { -w })
}

/// Signed 1-D noise (about [−1, 1]) with the lattice period `px` (0: none).
#[inline(always)]
fn raw1(x: f32, px: i32) -> f32 {
    let (ix, fx) = split(x);
    let (x0, x1) = corners(ix, px);
    lerp(fade(fx), grad1(perm(x0, 0), fx), grad1(perm(x1, 0), fx - 1.0)) * SCALE1
}

#[inline(always)]
fn raw2(x: f32, y: f32, px: i32, py: i32) -> f32 {
    let (ix, fx) = split(x);
    let (iy, fy) = split(y);
    let (x0, x1) = corners(ix, px);
    let (y0, y1) = corners(iy, py);
    let (hy0, hy1) = (perm(y0, 0), perm(y1, 0));
    let (gx, gy) = (fx - 1.0, fy - 1.0);
    let (u, v) = (fade(fx), fade(fy));
    let a = lerp(v, grad2(perm(x0, hy0), fx, fy), grad2(perm(x0, hy1), fx, gy));
    let b = lerp(v, grad2(perm(x1, hy0), gx, fy), grad2(perm(x1, hy1), gx, gy));
    lerp(u, a, b) * SCALE2
}

#[inline(always)]
fn raw3(p: [f32; 3], per: [i32; 3]) -> f32 {
    let (ix, fx) = split(p[0]);
    let (iy, fy) = split(p[1]);
    let (iz, fz) = split(p[2]);
    let (x0, x1) = corners(ix, per[0]);
    let (y0, y1) = corners(iy, per[1]);
    let (z0, z1) = corners(iz, per[2]);
    let (hz0, hz1) = (perm(z0, 0), perm(z1, 0));
    // The hash of the y-z edge (y_b, z_c), then of each corner with its x.
    let yz = [[perm(y0, hz0), perm(y0, hz1)], [perm(y1, hz0), perm(y1, hz1)]];
    let (gx, gy, gz) = (fx - 1.0, fy - 1.0, fz - 1.0);
    let (u, v, w) = (fade(fx), fade(fy), fade(fz));
    let edge = |xi: i32, dx: f32| {
        let c0 = lerp(w, grad3(perm(xi, yz[0][0]), dx, fy, fz), grad3(perm(xi, yz[0][1]), dx, fy, gz));
        let c1 = lerp(w, grad3(perm(xi, yz[1][0]), dx, gy, fz), grad3(perm(xi, yz[1][1]), dx, gy, gz));
        lerp(v, c0, c1)
    };
    lerp(u, edge(x0, fx), edge(x1, gx)) * SCALE3
}

#[inline(always)]
fn raw4(p: [f32; 3], t: f32, per: [i32; 4]) -> f32 {
    let q = [p[0], p[1], p[2], t];
    let mut f = [0.0f32; 4];
    let mut c = [[0i32; 2]; 4];
    for a in 0..4 {
        let (i, fa) = split(q[a]);
        let (c0, c1) = corners(i, per[a]);
        f[a] = fa;
        c[a] = [c0, c1];
    }
    let d = [[f[0], f[0] - 1.0], [f[1], f[1] - 1.0], [f[2], f[2] - 1.0], [f[3], f[3] - 1.0]];
    let fd = [fade(f[0]), fade(f[1]), fade(f[2]), fade(f[3])];
    // Hashes nest from t outwards: perm[x + perm[y + perm[z + perm[t]]]].
    let ht = [perm(c[3][0], 0), perm(c[3][1], 0)];
    let mut xs = [0.0f32; 2];
    for (bx, xv) in xs.iter_mut().enumerate() {
        let mut ys = [0.0f32; 2];
        for (by, yv) in ys.iter_mut().enumerate() {
            let mut zs = [0.0f32; 2];
            for (bz, zv) in zs.iter_mut().enumerate() {
                let g = |bt: usize| {
                    let h = perm(c[0][bx], perm(c[1][by], perm(c[2][bz], ht[bt])));
                    grad4(h, d[0][bx], d[1][by], d[2][bz], d[3][bt])
                };
                *zv = lerp(fd[3], g(0), g(1));
            }
            *yv = lerp(fd[2], zs[0], zs[1]);
        }
        *xv = lerp(fd[1], ys[0], ys[1]);
    }
    lerp(fd[0], xs[0], xs[1]) * SCALE4
}

#[inline(always)]
fn perlin1<const C: usize>(x: f32, px: i32) -> [f32; C] {
    std::array::from_fn(|k| finish(raw1(x + CHANNEL_OFFSETS[k][0], px), 1.0))
}

#[inline(always)]
fn perlin2<const C: usize>(x: f32, y: f32, px: i32, py: i32) -> [f32; C] {
    std::array::from_fn(|k| {
        let o = CHANNEL_OFFSETS[k];
        finish(raw2(x + o[0], y + o[1], px, py), 1.0)
    })
}

#[inline(always)]
fn perlin3<const C: usize>(p: [f32; 3], per: [i32; 3]) -> [f32; C] {
    std::array::from_fn(|k| {
        let o = CHANNEL_OFFSETS[k];
        finish(raw3([p[0] + o[0], p[1] + o[1], p[2] + o[2]], per), 1.0)
    })
}

#[inline(always)]
fn perlin4<const C: usize>(p: [f32; 3], t: f32, per: [i32; 4]) -> [f32; C] {
    std::array::from_fn(|k| {
        let o = CHANNEL_OFFSETS[k];
        finish(raw4([p[0] + o[0], p[1] + o[1], p[2] + o[2]], t + o[3], per), 1.0)
    })
}

/// `float noise(float x)`: 1-D gradient noise in [0, 1].
#[inline]
pub fn noise1(x: f32) -> f32 {
    perlin1::<1>(x, 0)[0]
}

/// `float noise(float x, float y)`: 2-D gradient noise in [0, 1].
#[inline]
pub fn noise2(x: f32, y: f32) -> f32 {
    perlin2::<1>(x, y, 0, 0)[0]
}

/// `float noise(point p)`: 3-D gradient noise in [0, 1].
#[inline]
pub fn noise3(p: [f32; 3]) -> f32 {
    perlin3::<1>(p, [0; 3])[0]
}

/// `float noise(point p, float t)`: 4-D gradient noise in [0, 1].
#[inline]
pub fn noise4(p: [f32; 3], t: f32) -> f32 {
    perlin4::<1>(p, t, [0; 4])[0]
}

/// Triple-valued `noise(float x)` (point/vector/colour result); channel 0 equals [`noise1`].
#[inline]
pub fn vnoise1(x: f32) -> [f32; 3] {
    perlin1::<3>(x, 0)
}

/// Triple-valued `noise(float x, float y)`; channel 0 equals [`noise2`].
#[inline]
pub fn vnoise2(x: f32, y: f32) -> [f32; 3] {
    perlin2::<3>(x, y, 0, 0)
}

/// Triple-valued `noise(point p)`; channel 0 equals [`noise3`].
#[inline]
pub fn vnoise3(p: [f32; 3]) -> [f32; 3] {
    perlin3::<3>(p, [0; 3])
}

/// Triple-valued `noise(point p, float t)`; channel 0 equals [`noise4`].
#[inline]
pub fn vnoise4(p: [f32; 3], t: f32) -> [f32; 3] {
    perlin4::<3>(p, t, [0; 4])
}

/// `float pnoise(float x, float period)`: [`noise1`] tiling with the rounded period (see the
/// module doc; a period below 0.5 means non-periodic).
#[inline]
pub fn pnoise1(x: f32, px: f32) -> f32 {
    perlin1::<1>(x, int_period(px))[0]
}

/// `float pnoise(float x, float y, float px, float py)`: periodic [`noise2`].
#[inline]
pub fn pnoise2(x: f32, y: f32, px: f32, py: f32) -> f32 {
    perlin2::<1>(x, y, int_period(px), int_period(py))[0]
}

/// `float pnoise(point p, point period)`: periodic [`noise3`].
#[inline]
pub fn pnoise3(p: [f32; 3], period: [f32; 3]) -> f32 {
    perlin3::<1>(p, period.map(int_period))[0]
}

/// `float pnoise(point p, float t, point pperiod, float tperiod)`: periodic [`noise4`].
#[inline]
pub fn pnoise4(p: [f32; 3], t: f32, period: [f32; 3], tperiod: f32) -> f32 {
    let per = [int_period(period[0]), int_period(period[1]), int_period(period[2]), int_period(tperiod)];
    perlin4::<1>(p, t, per)[0]
}

/// Triple-valued [`pnoise1`]; channel 0 equals it.
#[inline]
pub fn vpnoise1(x: f32, px: f32) -> [f32; 3] {
    perlin1::<3>(x, int_period(px))
}

/// Triple-valued [`pnoise2`]; channel 0 equals it.
#[inline]
pub fn vpnoise2(x: f32, y: f32, px: f32, py: f32) -> [f32; 3] {
    perlin2::<3>(x, y, int_period(px), int_period(py))
}

/// Triple-valued [`pnoise3`]; channel 0 equals it.
#[inline]
pub fn vpnoise3(p: [f32; 3], period: [f32; 3]) -> [f32; 3] {
    perlin3::<3>(p, period.map(int_period))
}

/// Triple-valued [`pnoise4`]; channel 0 equals it.
#[inline]
pub fn vpnoise4(p: [f32; 3], t: f32, period: [f32; 3], tperiod: f32) -> [f32; 3] {
    let per = [int_period(period[0]), int_period(period[1]), int_period(period[2]), int_period(tperiod)];
    perlin4::<3>(p, t, per)
}

/// Channel `k` of the cellnoise value of a cell hash: 24 bits as a value in [0, 1).
#[inline(always)]
fn cell_value(h: u32, k: u32) -> f32 {
    (mix(h.wrapping_add(k.wrapping_mul(0x9E37_79B9))) >> 8) as f32 * (1.0 / 16_777_216.0)
}

#[inline(always)]
fn cell_hash(q: &[f32]) -> u32 {
    let sum = q.iter().enumerate().fold(0u32, |s, (a, &x)| s.wrapping_add(term(split(x).0, a)));
    hash(CELL_SEED, sum)
}

#[inline(always)]
fn cell_triple(h: u32) -> [f32; 3] {
    [cell_value(h, 0), cell_value(h, 1), cell_value(h, 2)]
}

/// `float cellnoise(float x)`: a value in [0, 1) constant on each cell `[i, i+1)`.
#[inline]
pub fn cellnoise1(x: f32) -> f32 {
    cell_value(cell_hash(&[x]), 0)
}

/// `float cellnoise(float x, float y)`: constant on each unit square cell.
#[inline]
pub fn cellnoise2(x: f32, y: f32) -> f32 {
    cell_value(cell_hash(&[x, y]), 0)
}

/// `float cellnoise(point p)`: constant on each unit cube cell.
#[inline]
pub fn cellnoise3(p: [f32; 3]) -> f32 {
    cell_value(cell_hash(&p), 0)
}

/// `float cellnoise(point p, float t)`: constant on each 4-D unit cell.
#[inline]
pub fn cellnoise4(p: [f32; 3], t: f32) -> f32 {
    cell_value(cell_hash(&[p[0], p[1], p[2], t]), 0)
}

/// Triple-valued [`cellnoise1`]; channel 0 equals it, the other two are independent.
#[inline]
pub fn vcellnoise1(x: f32) -> [f32; 3] {
    cell_triple(cell_hash(&[x]))
}

/// Triple-valued [`cellnoise2`]; channel 0 equals it.
#[inline]
pub fn vcellnoise2(x: f32, y: f32) -> [f32; 3] {
    cell_triple(cell_hash(&[x, y]))
}

/// Triple-valued [`cellnoise3`]; channel 0 equals it.
#[inline]
pub fn vcellnoise3(p: [f32; 3]) -> [f32; 3] {
    cell_triple(cell_hash(&p))
}

/// Triple-valued [`cellnoise4`]; channel 0 equals it.
#[inline]
pub fn vcellnoise4(p: [f32; 3], t: f32) -> [f32; 3] {
    cell_triple(cell_hash(&[p[0], p[1], p[2], t]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Every noise form at one input, for the range and oddity tests.
    fn all_at(x: f32, y: f32, z: f32, t: f32, per: f32) -> Vec<f32> {
        let p = [x, y, z];
        let pp = [per; 3];
        let mut v = vec![noise1(x), noise2(x, y), noise3(p), noise4(p, t), pnoise1(x, per), pnoise2(x, y, per, per), pnoise3(p, pp), pnoise4(p, t, pp, per)];
        for a in [vnoise1(x), vnoise2(x, y), vnoise3(p), vnoise4(p, t), vpnoise1(x, per), vpnoise2(x, y, per, per), vpnoise3(p, pp), vpnoise4(p, t, pp, per)] {
            v.extend(a);
        }
        v
    }

    fn cells_at(x: f32, y: f32, z: f32, t: f32) -> Vec<f32> {
        let p = [x, y, z];
        let mut v = vec![cellnoise1(x), cellnoise2(x, y), cellnoise3(p), cellnoise4(p, t)];
        for a in [vcellnoise1(x), vcellnoise2(x, y), vcellnoise3(p), vcellnoise4(p, t)] {
            v.extend(a);
        }
        v
    }

    #[test]
    fn perlins_table_is_a_permutation_of_0_to_255() {
        let mut seen = [false; 256];
        for &v in &PERLIN_PERMUTATION {
            assert!(!seen[v as usize], "{v} twice");
            seen[v as usize] = true;
        }
    }

    #[test]
    // 3.14 is a test point (Perlin's own example input), not π.
    #[allow(clippy::approx_constant)]
    fn noise_matches_aqsis_at_measured_points() {
        // Aqsis 1.8.4's CqNoise1234::noise(x), (x, y), (x, y, z) and (x, y, z, t) at these
        // points, signed (its SL noise is 0.5·(1 + n)), measured by calling its libaqsis_math.
        let measured: [([f32; 4], [f64; 4]); 5] = [
            ([0.3, 1.7, -2.2, 5.5], [0.356156945, 0.102135293, -0.178596437, -0.0149093345]),
            ([3.14, 42.0, 7.0, 0.5], [-0.0922928378, 0.050233297, -0.128157169, 0.0]),
            ([-10.25, 0.125, 100.75, -3.3], [-0.183134764, -0.297424138, 0.134449363, 0.0301928949]),
            ([0.5, 0.5, 0.5, 0.5], [0.328999996, 0.0, 0.233999997, 0.326250017]),
            ([123.456, -78.9, 0.001, 9.99], [0.605753422, -0.166430742, -0.436039776, 0.0656131133]),
        ];
        for ([x, y, z, t], want) in measured {
            let got = [noise1(x), noise2(x, y), noise3([x, y, z]), noise4([x, y, z], t)];
            for (d, (g, w)) in got.iter().zip(want).enumerate() {
                let want = 0.5 * (1.0 + w);
                assert!((f64::from(*g) - want).abs() < 2e-6, "{}-D at {x} {y} {z} {t}: {g} vs Aqsis {want}", d + 1);
            }
        }
    }

    #[test]
    fn noise_is_one_half_at_lattice_points() {
        for i in -5..5 {
            let x = i as f32;
            let y = (i * 7 % 5) as f32;
            assert_eq!(noise1(x), 0.5);
            assert_eq!(noise2(x, y), 0.5);
            assert_eq!(noise3([x, y, -x]), 0.5);
            assert_eq!(noise4([x, y, -x], y + 2.0), 0.5);
            assert_eq!(vnoise3([x, y, 3.0])[0], 0.5);
        }
    }

    #[test]
    fn noise_mean_is_about_one_half_and_not_flat() {
        let n = 20_000;
        let (mut s1, mut s3, mut s4, mut sq3) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for i in 0..n {
            // An irrational-ish walk so samples are spread over many cells.
            let a = i as f32 * 0.618_034 + 0.1;
            let p = [a, a * 0.754_878 + 3.3, a * 0.569_840 - 7.1];
            s1 += noise1(a * 1.37) as f64;
            let v3 = noise3(p) as f64;
            s3 += v3;
            sq3 += (v3 - 0.5) * (v3 - 0.5);
            s4 += noise4(p, a * 0.3) as f64;
        }
        let n = n as f64;
        for m in [s1 / n, s3 / n, s4 / n] {
            assert!((m - 0.5).abs() < 0.01, "mean {m}");
        }
        let sd = (sq3 / n).sqrt();
        assert!(sd > 0.08 && sd < 0.3, "3-D standard deviation {sd}");
    }

    #[test]
    fn vector_channel_zero_is_the_float_noise_and_channels_differ() {
        let p = [0.3, 1.7, -2.2];
        assert_eq!(vnoise3(p)[0], noise3(p));
        assert_eq!(vnoise1(0.3)[0], noise1(0.3));
        assert_eq!(vnoise2(0.3, 1.7)[0], noise2(0.3, 1.7));
        assert_eq!(vnoise4(p, 0.9)[0], noise4(p, 0.9));
        assert_eq!(vpnoise3(p, [4.0; 3])[0], pnoise3(p, [4.0; 3]));
        assert_eq!(vcellnoise3(p)[0], cellnoise3(p));
        // Correlation between channels over many points is small.
        let (mut sab, mut saa, mut sbb) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..5000 {
            let a = i as f32 * 0.377;
            let v = vnoise3([a, a * 0.61 + 1.0, a * 0.23 - 4.0]);
            let (x, y) = (v[0] as f64 - 0.5, v[2] as f64 - 0.5);
            sab += x * y;
            saa += x * x;
            sbb += y * y;
        }
        let r = sab / (saa * sbb).sqrt();
        assert!(r.abs() < 0.1, "channel correlation {r}");
    }

    #[test]
    fn periods_round_to_nearest_and_small_ones_are_off() {
        assert_eq!(int_period(3.4), 3);
        assert_eq!(int_period(3.5), 4);
        assert_eq!(int_period(0.6), 1);
        assert_eq!(int_period(0.4), 0);
        assert_eq!(int_period(0.0), 0);
        assert_eq!(int_period(-5.0), 0);
        assert_eq!(int_period(f32::NAN), 0);
        assert_eq!(int_period(f32::INFINITY), 2_147_483_520);
        assert_eq!(int_period(1e10), 2_147_483_520);
        // Period 0 is plain noise.
        let p = [1.3, -0.4, 7.9];
        assert_eq!(pnoise3(p, [0.0; 3]), noise3(p));
        assert_eq!(pnoise1(2.7, -1.0), noise1(2.7));
        assert_eq!(pnoise4(p, 0.2, [0.0; 3], 0.0), noise4(p, 0.2));
    }

    #[test]
    fn odd_inputs_do_not_panic() {
        let odd = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::MAX, f32::MIN, 3e9, -3e9, 1e-40];
        for &a in &odd {
            for &b in &[0.25f32, a] {
                for &per in &[0.0f32, 1.0, 7.0, a, 1e10, -1e10] {
                    let v = all_at(a, b, 0.5, a, per);
                    for x in v {
                        assert!(x.is_nan() || (0.0..=1.0).contains(&x), "{a} {b} {per}: {x}");
                    }
                }
                for x in cells_at(a, b, 0.5, a) {
                    assert!((0.0..1.0).contains(&x), "{a} {b}: {x}");
                }
            }
        }
        // Far-away but finite: saturated cell, offset 0, so exactly 0.5.
        assert_eq!(noise3([3e9, 0.0, 0.0]), 0.5);
    }

    #[test]
    fn pinned_noise_values_regression_guard() {
        // Computed once from this implementation; any change to the hash, seeds, gradients,
        // fade or scaling moves these bits and must be deliberate.
        let got = [
            noise1(0.3).to_bits(),
            noise2(0.3, 1.7).to_bits(),
            noise3([0.3, 1.7, -2.2]).to_bits(),
            noise4([0.3, 1.7, -2.2], 5.5).to_bits(),
            pnoise3([10.3, 1.7, -2.2], [4.0, 4.0, 4.0]).to_bits(),
            vnoise3([0.3, 1.7, -2.2])[1].to_bits(),
            vnoise3([0.3, 1.7, -2.2])[2].to_bits(),
        ];
        assert_eq!(got, PINNED_NOISE, "got {got:#x?}");
    }

    #[test]
    fn pinned_cellnoise_values_regression_guard() {
        let got = [
            cellnoise1(0.3).to_bits(),
            cellnoise2(0.3, 1.7).to_bits(),
            cellnoise3([0.3, 1.7, -2.2]).to_bits(),
            cellnoise4([0.3, 1.7, -2.2], 5.5).to_bits(),
            vcellnoise3([0.3, 1.7, -2.2])[2].to_bits(),
        ];
        assert_eq!(got, PINNED_CELL, "got {got:#x?}");
    }

    // The bits of the calls above, in order (same at opt-level 0 and 3).
    const PINNED_NOISE: [u32; 7] = [0x3f2d_968d, 0x3f0d_12c5, 0x3ed2_4781, 0x3efc_2ee7, 0x3f07_5d21, 0x3ea8_ad46, 0x3eb4_3c5c];
    const PINNED_CELL: [u32; 5] = [0x3f68_b2d9, 0x3eb4_a512, 0x3f22_37d9, 0x3f3d_a6ac, 0x3ea2_c968];

    #[test]
    fn cellnoise_differs_between_neighbouring_cells() {
        let mut same = 0;
        let mut total = 0;
        for i in -50..50 {
            for j in -5..5 {
                let (x, y) = (i as f32 + 0.5, j as f32 + 0.5);
                let c = cellnoise2(x, y);
                for (dx, dy) in [(1.0, 0.0), (0.0, 1.0)] {
                    total += 1;
                    same += (cellnoise2(x + dx, y + dy) == c) as u32;
                }
                total += 1;
                same += (cellnoise1(x + 1.0) == cellnoise1(x)) as u32;
                let p = [x, y, 0.5];
                total += 1;
                same += (cellnoise3([x, y, 1.5]) == cellnoise3(p)) as u32;
                total += 1;
                same += (cellnoise4(p, 1.5) == cellnoise4(p, 0.5)) as u32;
            }
        }
        assert!(same * 100 < total, "{same} of {total} neighbours equal");
    }

    proptest! {
        #[test]
        fn noise_values_lie_in_unit_interval(
            x in -1e4f32..1e4, y in -1e4f32..1e4, z in -1e4f32..1e4, t in -1e4f32..1e4,
            per in -3.0f32..40.0,
        ) {
            for v in all_at(x, y, z, t, per) {
                prop_assert!((0.0..=1.0).contains(&v), "{v}");
            }
            for v in cells_at(x, y, z, t) {
                prop_assert!((0.0..1.0).contains(&v), "{v}");
            }
        }

        #[test]
        fn noise_is_continuous(
            x in -100.0f32..100.0, y in -100.0f32..100.0, z in -100.0f32..100.0,
            t in -100.0f32..100.0, d in prop::array::uniform4(-1e-3f32..1e-3),
        ) {
            let p = [x, y, z];
            let q = [x + d[0], y + d[1], z + d[2]];
            let s = t + d[3];
            // The gradients are bounded, so a step of 1e-3 per axis moves the value by a few
            // thousandths at most.
            let pairs = [
                (noise1(x), noise1(q[0])),
                (noise2(x, y), noise2(q[0], q[1])),
                (noise3(p), noise3(q)),
                (noise4(p, t), noise4(q, s)),
                (pnoise3(p, [5.0; 3]), pnoise3(q, [5.0; 3])),
                (vnoise3(p)[2], vnoise3(q)[2]),
                (vnoise4(p, t)[1], vnoise4(q, s)[1]),
            ];
            for (a, b) in pairs {
                prop_assert!((a - b).abs() < 0.02, "{a} vs {b}");
            }
        }

        #[test]
        fn pnoise_repeats_with_its_period(
            // Multiples of 1/1024 within ±2^10 are exact, and so are their sums with the
            // periods, so the results must be bitwise equal.
            xi in -1_000_000i32..1_000_000, yi in -1_000_000i32..1_000_000,
            zi in -1_000_000i32..1_000_000, ti in -1_000_000i32..1_000_000,
            per in prop::array::uniform4(1i32..17), k in prop::array::uniform4(-3i32..4),
        ) {
            let f = |i: i32| i as f32 / 1024.0;
            let (x, y, z, t) = (f(xi), f(yi), f(zi), f(ti));
            let pf = per.map(|p| p as f32);
            let sh = |a: usize| (k[a] * per[a]) as f32;
            let p = [x, y, z];
            let q = [x + sh(0), y + sh(1), z + sh(2)];
            let pp = [pf[0], pf[1], pf[2]];
            prop_assert_eq!(pnoise1(x, pf[0]), pnoise1(q[0], pf[0]));
            prop_assert_eq!(pnoise2(x, y, pf[0], pf[1]), pnoise2(q[0], q[1], pf[0], pf[1]));
            prop_assert_eq!(pnoise3(p, pp), pnoise3(q, pp));
            prop_assert_eq!(pnoise4(p, t, pp, pf[3]), pnoise4(q, t + sh(3), pp, pf[3]));
            // The other channels read the field at an offset input, whose sum rounds.
            for (a, b) in vpnoise3(p, pp).into_iter().zip(vpnoise3(q, pp)).chain(vpnoise4(p, t, pp, pf[3]).into_iter().zip(vpnoise4(q, t + sh(3), pp, pf[3]))) {
                prop_assert!((a - b).abs() < 1e-4, "{a} vs {b}");
            }
        }

        #[test]
        fn pnoise_repeats_for_arbitrary_floats(
            x in -100.0f32..100.0, y in -100.0f32..100.0, z in -100.0f32..100.0,
            per in prop::array::uniform3(1i32..9),
        ) {
            let pp = per.map(|p| p as f32);
            let p = [x, y, z];
            let q = [x + pp[0], y + pp[1], z + pp[2]];
            // Only the rounding of x + period separates the two.
            prop_assert!((pnoise3(p, pp) - pnoise3(q, pp)).abs() < 1e-4);
            prop_assert!((pnoise1(x, pp[0]) - pnoise1(q[0], pp[0])).abs() < 1e-4);
        }

        #[test]
        fn cellnoise_is_constant_within_a_cell(
            i in prop::array::uniform4(-10_000i32..10_000),
            a in prop::array::uniform4(0.0f32..1.0), b in prop::array::uniform4(0.0f32..1.0),
        ) {
            // Offsets stay inside [i, i+1) after rounding (i + 0.999.. could round up to i+1).
            let at = |o: [f32; 4]| o.map(|v| v.min(0.99));
            let (a, b) = (at(a), at(b));
            let pa = [i[0] as f32 + a[0], i[1] as f32 + a[1], i[2] as f32 + a[2], i[3] as f32 + a[3]];
            let pb = [i[0] as f32 + b[0], i[1] as f32 + b[1], i[2] as f32 + b[2], i[3] as f32 + b[3]];
            prop_assert_eq!(cellnoise1(pa[0]), cellnoise1(pb[0]));
            prop_assert_eq!(cellnoise2(pa[0], pa[1]), cellnoise2(pb[0], pb[1]));
            prop_assert_eq!(vcellnoise3([pa[0], pa[1], pa[2]]), vcellnoise3([pb[0], pb[1], pb[2]]));
            prop_assert_eq!(
                vcellnoise4([pa[0], pa[1], pa[2]], pa[3]),
                vcellnoise4([pb[0], pb[1], pb[2]], pb[3])
            );
        }
    }
}
