//! Global motion compensation (GMC) of the camera between frames, as BoT-SORT's
//! `GMC(method="sparseOptFlow")` in ultralytics 8.4.190 (`ultralytics/trackers/utils/gmc.py`,
//! `apply_sparseoptflow`) computes it with OpenCV:
//!
//! 1. gray = `cv2.cvtColor(BGR2GRAY)` (fixed-point BT.601 weights), shrunk by `downscale`
//!    (`cv2.resize`, INTER_LINEAR, which OpenCV runs as a 2×2 area mean for an exact factor 2);
//! 2. Shi–Tomasi corners, `cv2.goodFeaturesToTrack` with the installed ultralytics' parameters
//!    (maxCorners 400, qualityLevel 0.01, minDistance 0, blockSize 3, no Harris);
//! 3. on the first frame (or after a frame without corners) only store frame and corners and
//!    return identity;
//! 4. otherwise pyramidal Lucas–Kanade, `cv2.calcOpticalFlowPyrLK` with its defaults (21×21
//!    window, 3 levels, 30 iterations or ε 0.01, min-eigenvalue threshold 1e-4), of the previous
//!    corners from the previous frame into this one; the points with status 1 are kept;
//! 5. with more than 4 of them, `cv2.estimateAffinePartial2D(RANSAC)` (4-DOF similarity,
//!    threshold 3 px, at most 2000 iterations, confidence 0.99, then refinement on the inliers);
//!    its translation is multiplied by `downscale`; identity when there are too few points or the
//!    estimation fails;
//! 6. this frame and its corners (found in step 2, not the tracked ones) become the previous.
//!
//! No crate provides OpenCV's Shi–Tomasi selection (threshold, 3×3 non-maximum suppression, sort),
//! its pyramidal LK tracker, or a RANSAC partial-affine estimator, so they are written here and
//! follow OpenCV's arithmetic where it is cheap to do so (integer pyramids and Scharr
//! derivatives, 14-bit fixed-point bilinear patches, reflect-101 borders; LK's window sums are
//! exact integers, converted to f32 once, where OpenCV adds the same integer products in f32
//! lanes). Speed (≈ 5–8 ms per 640 × 480 frame on 2 busy cores, OpenCV ≈ 8): separable integer
//! filters on padded planes, window rows 24 wide for whole SIMD vectors (AVX2 when the CPU has
//! it, the same bits either way), and each frame's pyramid built once, as LK's next image and then
//! as the following frame's previous one. Differences from OpenCV: RANSAC draws its samples from a fixed-seed ChaCha generator rather than
//! OpenCV's RNG (so the chosen inlier set can differ in borderline cases), and the final
//! Levenberg–Marquardt refinement is replaced by the closed-form least-squares similarity on the
//! inliers, the point LM converges to (the residuals are linear in the 4 parameters).

use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A single-channel image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Gray {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Gray {
    fn row(&self, y: usize) -> &[u8] {
        &self.data[y * self.width..(y + 1) * self.width]
    }
}

/// OpenCV's BORDER_REFLECT_101 index (`gfedcb|abcdefgh|gfedcba`).
fn reflect101(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let mut i = i;
    while i < 0 || i >= n {
        i = if i < 0 { -i } else { 2 * n - 2 - i };
    }
    i as usize
}

/// `src` (`w × h`, row-major) with `p` pixels of reflect-101 border on every side, converted by
/// `f`; the padded image's stride is `w + 2p`.
fn pad_reflect<S: Copy, T: Copy + Default>(
    src: &[S],
    w: usize,
    h: usize,
    p: usize,
    f: impl Fn(S) -> T,
) -> Vec<T> {
    let stride = w + 2 * p;
    let mut out = vec![T::default(); stride * (h + 2 * p)];
    let left: Vec<usize> = (0..p)
        .map(|x| reflect101(x as isize - p as isize, w))
        .collect();
    let right: Vec<usize> = (0..p).map(|x| reflect101((w + x) as isize, w)).collect();
    for (y, dst) in out.chunks_exact_mut(stride).enumerate() {
        let row = &src[reflect101(y as isize - p as isize, h) * w..][..w];
        for (d, &x) in dst[..p].iter_mut().zip(&left) {
            *d = f(row[x]);
        }
        for (d, &s) in dst[p..p + w].iter_mut().zip(row) {
            *d = f(s);
        }
        for (d, &x) in dst[p + w..].iter_mut().zip(&right) {
            *d = f(row[x]);
        }
    }
    out
}

/// `cv2.cvtColor(COLOR_BGR2GRAY)` of the frame (ultralytics gets BGR frames; ours are RGB, so
/// R takes 0.299): Y = (4899 R + 9617 G + 1868 B + 2¹³) >> 14.
pub fn to_gray(rgb: &RgbImage) -> Gray {
    let data = rgb
        .as_raw()
        .chunks_exact(3)
        .map(|p| {
            ((4899 * p[0] as u32 + 9617 * p[1] as u32 + 1868 * p[2] as u32 + 8192) >> 14) as u8
        })
        .collect();
    Gray {
        width: rgb.width() as usize,
        height: rgb.height() as usize,
        data,
    }
}

/// `cv2.resize(gray, (w // s, h // s))` (INTER_LINEAR). For s = 2 and even sizes OpenCV switches to
/// the 2×2 area mean, (a + b + c + d + 2) >> 2; otherwise bilinear with half-pixel centres
/// (in floating point here, OpenCV uses 11-bit fixed point — may differ by one grey level).
pub fn downscale(g: &Gray, s: u32) -> Gray {
    let s = s.max(1) as usize;
    if s == 1 {
        return g.clone();
    }
    let (w, h) = (g.width / s, g.height / s);
    let mut data = Vec::with_capacity(w * h);
    if s == 2 && g.width == 2 * w && g.height == 2 * h {
        for y in 0..h {
            let (r0, r1) = (g.row(2 * y), g.row(2 * y + 1));
            data.extend(r0.chunks_exact(2).zip(r1.chunks_exact(2)).map(|(a, b)| {
                ((a[0] as u32 + a[1] as u32 + b[0] as u32 + b[1] as u32 + 2) >> 2) as u8
            }));
        }
    } else {
        let at = |x: usize, y: usize| g.data[y * g.width + x] as f64;
        let (fx, fy) = (g.width as f64 / w as f64, g.height as f64 / h as f64);
        for y in 0..h {
            let sy = ((y as f64 + 0.5) * fy - 0.5).max(0.0);
            let (y0, b) = (sy.floor() as usize, sy - sy.floor());
            let y1 = (y0 + 1).min(g.height - 1);
            for x in 0..w {
                let sx = ((x as f64 + 0.5) * fx - 0.5).max(0.0);
                let (x0, a) = (sx.floor() as usize, sx - sx.floor());
                let x1 = (x0 + 1).min(g.width - 1);
                let v = (1.0 - b) * ((1.0 - a) * at(x0, y0) + a * at(x1, y0))
                    + b * ((1.0 - a) * at(x0, y1) + a * at(x1, y1));
                data.push(v.round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    Gray {
        width: w,
        height: h,
        data,
    }
}

/// Shi–Tomasi parameters (`cv2.goodFeaturesToTrack`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureParams {
    pub max_corners: usize,
    pub quality_level: f32,
    pub min_distance: f32,
}

impl Default for FeatureParams {
    /// The installed ultralytics 8.4.190's `feature_params` (maxCorners 400, minDistance 0;
    /// upstream releases use 1000 and 1 — minDistance 1 rejects nothing between integer pixels).
    fn default() -> Self {
        FeatureParams {
            max_corners: 400,
            quality_level: 0.01,
            min_distance: 0.0,
        }
    }
}

/// The unnormalised 3×3 box sum of a plane, reflect-101 borders, each output summed row by row
/// from 0 (a fixed order, so the f32 result does not depend on how the loop is vectorised).
fn box3(plane: &[f32], w: usize, h: usize) -> Vec<f32> {
    let p = pad_reflect(plane, w, h, 1, |v| v);
    let s = w + 2;
    let mut out = vec![0f32; w * h];
    for (y, o) in out.chunks_exact_mut(w).enumerate() {
        let (r0, r1, r2) = (
            &p[y * s..][..s],
            &p[(y + 1) * s..][..s],
            &p[(y + 2) * s..][..s],
        );
        for x in 0..w {
            o[x] = 0.0
                + r0[x]
                + r0[x + 1]
                + r0[x + 2]
                + r1[x]
                + r1[x + 1]
                + r1[x + 2]
                + r2[x]
                + r2[x + 1]
                + r2[x + 2];
        }
    }
    out
}

/// `cv2.cornerMinEigenVal(blockSize 3, ksize 3)`: per pixel the smaller eigenvalue of the
/// structure tensor summed over the 3×3 block, with OpenCV's scaling (1/(4·3·255) on the Sobel
/// derivatives) and reflect-101 borders.
pub fn min_eigen_response(g: &Gray) -> Vec<f32> {
    let (w, h) = (g.width, g.height);
    let p = pad_reflect(&g.data, w, h, 1, i32::from);
    let s = w + 2;
    let scale = 1.0f32 / (4.0 * 3.0 * 255.0);
    let (mut xx, mut xy, mut yy) = (vec![0f32; w * h], vec![0f32; w * h], vec![0f32; w * h]);
    for y in 0..h {
        let (r0, r1, r2) = (
            &p[y * s..][..s],
            &p[(y + 1) * s..][..s],
            &p[(y + 2) * s..][..s],
        );
        let (oxx, oxy, oyy) = (
            &mut xx[y * w..][..w],
            &mut xy[y * w..][..w],
            &mut yy[y * w..][..w],
        );
        for x in 0..w {
            // The Sobel sums are small integers, exact in f32 as OpenCV's float Sobel has them.
            let dx = (r0[x + 2] - r0[x]) + 2 * (r1[x + 2] - r1[x]) + (r2[x + 2] - r2[x]);
            let dy = (r2[x] - r0[x]) + 2 * (r2[x + 1] - r0[x + 1]) + (r2[x + 2] - r0[x + 2]);
            let (dx, dy) = (dx as f32 * scale, dy as f32 * scale);
            oxx[x] = dx * dx;
            oxy[x] = dx * dy;
            oyy[x] = dy * dy;
        }
    }
    let (sxx, sxy, syy) = (box3(&xx, w, h), box3(&xy, w, h), box3(&yy, w, h));
    sxx.iter()
        .zip(&sxy)
        .zip(&syy)
        .map(|((&a, &b), &c)| {
            let (a, c) = (a * 0.5, c * 0.5);
            (a + c) - ((a - c) * (a - c) + b * b).sqrt()
        })
        .collect()
}

/// `cv2.goodFeaturesToTrack`: responses above quality·max that are 3×3 local maxima (border
/// pixels excluded), strongest first (ties: later pixel first, as OpenCV's pointer comparison),
/// at least `min_distance` apart, at most `max_corners`.
pub fn good_features_to_track(g: &Gray, p: &FeatureParams) -> Vec<[f32; 2]> {
    let (w, h) = (g.width, g.height);
    if w < 3 || h < 3 {
        return Vec::new();
    }
    let mut eig = min_eigen_response(g);
    let max = eig.iter().cloned().fold(f32::MIN, f32::max);
    let thresh = max * p.quality_level;
    for v in eig.iter_mut() {
        if *v <= thresh {
            *v = 0.0;
        }
    }
    let mut cand: Vec<usize> = Vec::new();
    for y in 1..h - 1 {
        let (r0, r1, r2) = (
            &eig[(y - 1) * w..][..w],
            &eig[y * w..][..w],
            &eig[(y + 1) * w..][..w],
        );
        for x in 1..w - 1 {
            let v = r1[x];
            if v == 0.0 {
                continue;
            }
            let n = [
                r0[x - 1],
                r0[x],
                r0[x + 1],
                r1[x - 1],
                r1[x + 1],
                r2[x - 1],
                r2[x],
                r2[x + 1],
            ];
            if n.iter().all(|&u| u <= v) {
                cand.push(y * w + x);
            }
        }
    }
    cand.sort_unstable_by(|&a, &b| eig[b].partial_cmp(&eig[a]).unwrap().then(b.cmp(&a)));
    let limit = if p.max_corners == 0 {
        usize::MAX
    } else {
        p.max_corners
    };
    let mut out: Vec<[f32; 2]> = Vec::new();
    let md2 = p.min_distance * p.min_distance;
    for idx in cand {
        if out.len() >= limit {
            break;
        }
        let c = [(idx % w) as f32, (idx / w) as f32];
        if p.min_distance >= 1.0
            && out
                .iter()
                .any(|q| (q[0] - c[0]).powi(2) + (q[1] - c[1]).powi(2) < md2)
        {
            continue;
        }
        out.push(c);
    }
    out
}

/// `cv2.pyrDown`: 5×5 binomial filter [1 4 6 4 1]²/256, reflect-101, every second pixel,
/// size ((w+1)/2, (h+1)/2), integer rounding (separable: the integer sums are exact).
fn pyr_down(g: &Gray) -> Gray {
    let (w, h) = (g.width.div_ceil(2), g.height.div_ceil(2));
    let p = pad_reflect(&g.data, g.width, g.height, 2, i32::from);
    let s = g.width + 4;
    // Horizontal pass at the even columns, every padded row.
    let mut hor = vec![0i32; w * (g.height + 4)];
    for (r, o) in p.chunks_exact(s).zip(hor.chunks_exact_mut(w)) {
        for (x, o) in o.iter_mut().enumerate() {
            let q = &r[2 * x..2 * x + 5];
            *o = q[0] + 4 * q[1] + 6 * q[2] + 4 * q[3] + q[4];
        }
    }
    let mut data = vec![0u8; w * h];
    for (y, o) in data.chunks_exact_mut(w).enumerate() {
        let r = |j: usize| &hor[(2 * y + j) * w..][..w];
        let (r0, r1, r2, r3, r4) = (r(0), r(1), r(2), r(3), r(4));
        for x in 0..w {
            o[x] = ((r0[x] + 4 * r1[x] + 6 * r2[x] + 4 * r3[x] + r4[x] + 128) >> 8) as u8;
        }
    }
    Gray {
        width: w,
        height: h,
        data,
    }
}

/// Padding (pixels) around each pyramid level, ≥ the window size plus one for interpolation.
const PAD: usize = 22;
const WIN: usize = 21;
/// Window rows are computed 24 wide (whole SIMD vectors); the 3 extra columns get zero
/// derivatives, so they add nothing to the sums, and each plane has `SLACK` elements after its
/// end for the last row's overhang.
const WX: usize = 24;
const SLACK: usize = WX - WIN + 1;

/// One pyramid level padded by `PAD` on every side: the image reflect-101, and its Scharr
/// derivatives (OpenCV's `calcSharrDeriv`, unnormalised i16) zero outside the image.
struct Level {
    w: usize,
    h: usize,
    stride: usize,
    img: Vec<i16>,
    /// ∂/∂x and ∂/∂y (empty without derivatives).
    dx: Vec<i16>,
    dy: Vec<i16>,
}

impl Level {
    fn new(g: &Gray, with_deriv: bool) -> Self {
        let (w, h) = (g.width, g.height);
        let stride = w + 2 * PAD;
        let mut img = pad_reflect(&g.data, w, h, PAD, i16::from);
        let plane = img.len();
        img.resize(plane + SLACK, 0);
        let (mut dx, mut dy) = (Vec::new(), Vec::new());
        if with_deriv {
            dx = vec![0i16; plane + SLACK];
            dy = vec![0i16; plane + SLACK];
            // Reflect-101 neighbours come from the padded image itself.
            let (mut t0, mut t1) = (vec![0i32; w + 2], vec![0i32; w + 2]);
            for y in 0..h {
                let row = |j: usize| &img[(y + PAD + j - 1) * stride + PAD - 1..][..w + 2];
                let (u, c, d) = (row(0), row(1), row(2));
                // Vertical pass: t0 = 3(up + down) + 10·centre, t1 = down − up; then horizontal.
                for x in 0..w + 2 {
                    let (u, c, d) = (u[x] as i32, c[x] as i32, d[x] as i32);
                    t0[x] = (u + d) * 3 + c * 10;
                    t1[x] = d - u;
                }
                let o = (y + PAD) * stride + PAD;
                let (ox, oy) = (&mut dx[o..o + w], &mut dy[o..o + w]);
                for x in 0..w {
                    ox[x] = (t0[x + 2] - t0[x]) as i16;
                    oy[x] = ((t1[x] + t1[x + 2]) * 3 + t1[x + 1] * 10) as i16;
                }
            }
        }
        Level {
            w,
            h,
            stride,
            img,
            dx,
            dy,
        }
    }
}

/// A Lucas–Kanade image pyramid (`cv2.buildOpticalFlowPyramid`), with or without derivatives.
pub struct Pyramid(Vec<Level>);

impl Pyramid {
    pub fn new(g: &Gray, max_level: usize, with_deriv: bool) -> Pyramid {
        // buildOpticalFlowPyramid stops before a level whose side would be ≤ the window size.
        let mut levels = vec![Level::new(g, with_deriv)];
        let mut cur = None;
        for _ in 0..max_level {
            let last: &Gray = cur.as_ref().unwrap_or(g);
            let (nw, nh) = (last.width.div_ceil(2), last.height.div_ceil(2));
            if nw <= WIN || nh <= WIN {
                break;
            }
            let next = pyr_down(last);
            levels.push(Level::new(&next, with_deriv));
            cur = Some(next);
        }
        Pyramid(levels)
    }

    fn has_derivatives(&self) -> bool {
        !self.0[0].dx.is_empty()
    }
}

#[inline(always)]
fn descale(x: i32, n: u32) -> i32 {
    (x + (1 << (n - 1))) >> n
}

/// OpenCV's 14-bit bilinear weights for the fractional offsets (a, b).
fn weights(a: f32, b: f32) -> [i32; 4] {
    let s = (1 << 14) as f32;
    let w00 = ((1.0 - a) * (1.0 - b) * s).round_ties_even() as i32;
    let w01 = (a * (1.0 - b) * s).round_ties_even() as i32;
    let w10 = ((1.0 - a) * b * s).round_ties_even() as i32;
    [w00, w01, w10, (1 << 14) - w00 - w01 - w10]
}

/// One row of a plane, 14-bit bilinear at the weights `wt`, descaled by `n` bits: `out[x]` from
/// `r0[x], r0[x+1], r1[x], r1[x+1]`.
#[inline(always)]
fn interpolate_row(r0: &[i16], r1: &[i16], wt: &[i32; 4], n: u32, out: &mut [i16; WX]) {
    let (r0, r1) = (&r0[..WX + 1], &r1[..WX + 1]);
    for x in 0..WX {
        out[x] = descale(
            r0[x] as i32 * wt[0]
                + r0[x + 1] as i32 * wt[1]
                + r1[x] as i32 * wt[2]
                + r1[x + 1] as i32 * wt[3],
            n,
        ) as i16;
    }
}

/// Σ a·b over a window row, exact (|a·b| < 2²⁶, 24 terms).
#[inline(always)]
fn dot_row(a: &[i16; WX], b: &[i16; WX]) -> i32 {
    a.iter().zip(b).map(|(&a, &b)| a as i32 * b as i32).sum()
}

/// The tracker proper, generic over the instruction set it is compiled for (the arithmetic is
/// integer up to the window sums, so every build gives the same bits).
#[inline(always)]
fn track_points(pp: &Pyramid, np: &Pyramid, pts: &[[f32; 2]]) -> (Vec<[f32; 2]>, Vec<bool>) {
    let levels = pp.0.len().min(np.0.len());
    let half = (WIN as f32 - 1.0) * 0.5;
    let mut out = pts.to_vec();
    let mut status = vec![true; pts.len()];
    let mut ival = [[0i16; WX]; WIN];
    let mut ixv = [[0i16; WX]; WIN];
    let mut iyv = [[0i16; WX]; WIN];
    let mut jrow = [0i16; WX];
    let flt = 1.0 / (1u32 << 20) as f32;
    let wn = WIN as isize;
    for (k, p) in pts.iter().enumerate() {
        for level in (0..levels).rev() {
            let (li, lj) = (&pp.0[level], &np.0[level]);
            let sc = 1.0 / (1u32 << level) as f32;
            let mut prev_pt = [p[0] * sc, p[1] * sc];
            let mut next_pt = if level == levels - 1 {
                prev_pt
            } else {
                [out[k][0] * 2.0, out[k][1] * 2.0]
            };
            out[k] = next_pt;
            prev_pt = [prev_pt[0] - half, prev_pt[1] - half];
            let ip = [prev_pt[0].floor() as isize, prev_pt[1].floor() as isize];
            if ip[0] < -wn || ip[0] >= li.w as isize || ip[1] < -wn || ip[1] >= li.h as isize {
                if level == 0 {
                    status[k] = false;
                }
                continue;
            }
            let wt = weights(prev_pt[0] - ip[0] as f32, prev_pt[1] - ip[1] as f32);
            let (mut a11, mut a12, mut a22) = (0i64, 0i64, 0i64);
            let s = li.stride;
            let origin = (ip[1] + PAD as isize) as usize * s + (ip[0] + PAD as isize) as usize;
            for y in 0..WIN {
                let o = origin + y * s;
                interpolate_row(&li.img[o..], &li.img[o + s..], &wt, 9, &mut ival[y]);
                interpolate_row(&li.dx[o..], &li.dx[o + s..], &wt, 14, &mut ixv[y]);
                interpolate_row(&li.dy[o..], &li.dy[o + s..], &wt, 14, &mut iyv[y]);
                ixv[y][WIN..].fill(0);
                iyv[y][WIN..].fill(0);
                a11 += dot_row(&ixv[y], &ixv[y]) as i64;
                a12 += dot_row(&ixv[y], &iyv[y]) as i64;
                a22 += dot_row(&iyv[y], &iyv[y]) as i64;
            }
            let (a11, a12, a22) = (a11 as f32 * flt, a12 as f32 * flt, a22 as f32 * flt);
            let det = a11 * a22 - a12 * a12;
            let min_eig = (a22 + a11 - ((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12).sqrt())
                / (2 * WIN * WIN) as f32;
            if min_eig < 1e-4 || det < f32::EPSILON {
                if level == 0 {
                    status[k] = false;
                }
                continue;
            }
            let inv = 1.0 / det;
            next_pt = [next_pt[0] - half, next_pt[1] - half];
            let mut prev_delta = [0f32; 2];
            let s = lj.stride;
            for j in 0..30 {
                let inx = [next_pt[0].floor() as isize, next_pt[1].floor() as isize];
                if inx[0] < -wn
                    || inx[0] >= lj.w as isize
                    || inx[1] < -wn
                    || inx[1] >= lj.h as isize
                {
                    if level == 0 {
                        status[k] = false;
                    }
                    break;
                }
                let wt = weights(next_pt[0] - inx[0] as f32, next_pt[1] - inx[1] as f32);
                let origin =
                    (inx[1] + PAD as isize) as usize * s + (inx[0] + PAD as isize) as usize;
                let (mut b1, mut b2) = (0i64, 0i64);
                for y in 0..WIN {
                    let o = origin + y * s;
                    interpolate_row(&lj.img[o..], &lj.img[o + s..], &wt, 9, &mut jrow);
                    // |J − I| < 2¹³ (both have 5 fractional bits), so the difference fits i16.
                    for x in 0..WX {
                        jrow[x] -= ival[y][x];
                    }
                    b1 += dot_row(&jrow, &ixv[y]) as i64;
                    b2 += dot_row(&jrow, &iyv[y]) as i64;
                }
                let (b1, b2) = (b1 as f32 * flt, b2 as f32 * flt);
                let delta = [(a12 * b2 - a22 * b1) * inv, (a12 * b1 - a11 * b2) * inv];
                next_pt = [next_pt[0] + delta[0], next_pt[1] + delta[1]];
                out[k] = [next_pt[0] + half, next_pt[1] + half];
                if delta[0] * delta[0] + delta[1] * delta[1] <= 0.01 * 0.01 {
                    break;
                }
                if j > 0
                    && (delta[0] + prev_delta[0]).abs() < 0.01
                    && (delta[1] + prev_delta[1]).abs() < 0.01
                {
                    out[k] = [out[k][0] - delta[0] * 0.5, out[k][1] - delta[1] * 0.5];
                    break;
                }
                prev_delta = delta;
            }
        }
    }
    (out, status)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn track_points_avx2(pp: &Pyramid, np: &Pyramid, pts: &[[f32; 2]]) -> (Vec<[f32; 2]>, Vec<bool>) {
    track_points(pp, np, pts)
}

/// `cv2.calcOpticalFlowPyrLK` on prebuilt pyramids (`prev` with derivatives): the tracked points
/// and their status.
pub fn lucas_kanade_pyramids(
    prev: &Pyramid,
    next: &Pyramid,
    pts: &[[f32; 2]],
) -> (Vec<[f32; 2]>, Vec<bool>) {
    assert!(
        prev.has_derivatives(),
        "the previous pyramid needs its derivatives"
    );
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { track_points_avx2(prev, next, pts) };
    }
    track_points(prev, next, pts)
}

/// `cv2.calcOpticalFlowPyrLK(prev, next, pts, None)` with the default 21×21 window, maxLevel 3,
/// criteria (COUNT|EPS, 30, 0.01), minEigThreshold 1e-4: the tracked points and their status.
/// The window sums are exact integers converted to f32 once (OpenCV sums the same integer
/// products in f32 lanes; the two agree to ~1e-5 px).
pub fn lucas_kanade(
    prev: &Gray,
    next: &Gray,
    pts: &[[f32; 2]],
    max_level: usize,
) -> (Vec<[f32; 2]>, Vec<bool>) {
    lucas_kanade_pyramids(
        &Pyramid::new(prev, max_level, true),
        &Pyramid::new(next, max_level, false),
        pts,
    )
}

/// The least-squares 4-DOF similarity q ≈ [[a, −b], [b, a]] p + t (closed form; exact for two
/// distinct points), as [[a, −b, tx], [b, a, ty]]; None when the points coincide.
pub fn fit_similarity(src: &[[f64; 2]], dst: &[[f64; 2]]) -> Option<[[f64; 3]; 2]> {
    let n = src.len() as f64;
    if src.is_empty() {
        return None;
    }
    let (mut ps, mut qs) = ([0.0; 2], [0.0; 2]);
    for (p, q) in src.iter().zip(dst) {
        ps = [ps[0] + p[0], ps[1] + p[1]];
        qs = [qs[0] + q[0], qs[1] + q[1]];
    }
    let (pm, qm) = ([ps[0] / n, ps[1] / n], [qs[0] / n, qs[1] / n]);
    let (mut sxx, mut sa, mut sb) = (0.0, 0.0, 0.0);
    for (p, q) in src.iter().zip(dst) {
        let (px, py, qx, qy) = (p[0] - pm[0], p[1] - pm[1], q[0] - qm[0], q[1] - qm[1]);
        sxx += px * px + py * py;
        sa += px * qx + py * qy;
        sb += px * qy - py * qx;
    }
    if sxx <= f64::EPSILON * (1.0 + pm[0].abs() + pm[1].abs()) {
        return None;
    }
    let (a, b) = (sa / sxx, sb / sxx);
    Some([
        [a, -b, qm[0] - (a * pm[0] - b * pm[1])],
        [b, a, qm[1] - (b * pm[0] + a * pm[1])],
    ])
}

fn sq_err(m: &[[f64; 3]; 2], p: &[f64; 2], q: &[f64; 2]) -> f64 {
    let x = m[0][0] * p[0] + m[0][1] * p[1] + m[0][2] - q[0];
    let y = m[1][0] * p[0] + m[1][1] * p[1] + m[1][2] - q[1];
    x * x + y * y
}

/// OpenCV's `RANSACUpdateNumIters`.
fn ransac_update_num_iters(p: f64, ep: f64, model_points: i32, max_iters: usize) -> usize {
    let p = p.clamp(0.0, 1.0);
    let ep = ep.clamp(0.0, 1.0);
    let num = (1.0 - p).max(f64::MIN_POSITIVE);
    let denom = 1.0 - (1.0 - ep).powi(model_points);
    if denom < f64::MIN_POSITIVE {
        return 0;
    }
    let (num, denom) = (num.ln(), denom.ln());
    if denom >= 0.0 || -num >= max_iters as f64 * -denom {
        max_iters
    } else {
        (num / denom).round() as usize
    }
}

/// `cv2.estimateAffinePartial2D(src, dst, RANSAC, ransacReprojThreshold, maxIters, confidence)`:
/// 2-point similarity hypotheses, inliers at squared error ≤ threshold², the adaptive iteration
/// bound of OpenCV, then the least-squares similarity over the best inlier set. Returns the
/// warp and the inlier mask; None when no hypothesis has 2 inliers.
pub fn estimate_affine_partial_2d(
    src: &[[f64; 2]],
    dst: &[[f64; 2]],
    threshold: f64,
    max_iters: usize,
    confidence: f64,
    seed: u64,
) -> Option<([[f64; 3]; 2], Vec<bool>)> {
    let n = src.len();
    if n < 2 || dst.len() != n {
        return None;
    }
    let t2 = threshold * threshold;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut best_count, mut best_mask) = (0usize, vec![false; n]);
    let mut mask = vec![false; n];
    let mut niters = max_iters;
    let mut iter = 0;
    while iter < niters {
        iter += 1;
        let model = if n == 2 {
            fit_similarity(src, dst)
        } else {
            // Two distinct indices whose source points differ (a few tries, as getSubset).
            let mut m = None;
            for _ in 0..100 {
                let i = rng.gen_range(0..n);
                let j = rng.gen_range(0..n);
                if i == j {
                    continue;
                }
                m = fit_similarity(&[src[i], src[j]], &[dst[i], dst[j]]);
                if m.is_some() {
                    break;
                }
            }
            m
        };
        let Some(model) = model else {
            if n == 2 {
                return None;
            }
            continue;
        };
        let mut count = 0;
        for k in 0..n {
            mask[k] = sq_err(&model, &src[k], &dst[k]) <= t2;
            count += mask[k] as usize;
        }
        if count > best_count.max(1) {
            best_count = count;
            best_mask.copy_from_slice(&mask);
            niters = ransac_update_num_iters(confidence, (n - count) as f64 / n as f64, 2, niters);
        }
        if n == 2 {
            break;
        }
    }
    if best_count < 2 {
        return None;
    }
    let (s, d): (Vec<_>, Vec<_>) = (0..n)
        .filter(|&k| best_mask[k])
        .map(|k| (src[k], dst[k]))
        .unzip();
    fit_similarity(&s, &d).map(|m| (m, best_mask))
}

/// ultralytics' `GMC(method="sparseOptFlow", downscale)`.
pub struct SparseOpticalFlow {
    downscale: u32,
    pub features: FeatureParams,
    /// The previous frame's pyramid (with derivatives, built once when it was the current frame)
    /// and its corners.
    prev: Option<(Pyramid, Vec<[f32; 2]>)>,
}

const IDENTITY: [[f64; 3]; 2] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
const RANSAC_SEED: u64 = 0x6d6f_7469_6f6e;
const MAX_LEVEL: usize = 3;

impl SparseOpticalFlow {
    pub fn new(downscale: u32) -> Self {
        SparseOpticalFlow {
            downscale: downscale.max(1),
            features: FeatureParams::default(),
            prev: None,
        }
    }

    /// The 2×3 affine warp [[a, b, tx], [c, d, ty]] taking the previous frame's pixel coordinates to
    /// this frame's (identity for the first frame or when it cannot be estimated).
    pub fn apply(&mut self, rgb: &RgbImage) -> [[f64; 3]; 2] {
        let frame = downscale(&to_gray(rgb), self.downscale);
        let keypoints = good_features_to_track(&frame, &self.features);
        let mut h = IDENTITY;
        // `prevKeyPoints is None` in ultralytics when goodFeaturesToTrack found no corner.
        let prev = self.prev.take().filter(|(_, k)| !k.is_empty());
        // This frame's pyramid serves as LK's next image now and as its previous one on the next
        // frame (so it carries derivatives); not needed at all when neither happens.
        let pyramid = (prev.is_some() || !keypoints.is_empty())
            .then(|| Pyramid::new(&frame, MAX_LEVEL, true));
        if let (Some((prev_pyramid, prev_pts)), Some(pyramid)) = (prev, &pyramid) {
            let (tracked, status) = lucas_kanade_pyramids(&prev_pyramid, pyramid, &prev_pts);
            let (src, dst): (Vec<[f64; 2]>, Vec<[f64; 2]>) = (0..prev_pts.len())
                .filter(|&k| status[k])
                .map(|k| {
                    (
                        [prev_pts[k][0] as f64, prev_pts[k][1] as f64],
                        [tracked[k][0] as f64, tracked[k][1] as f64],
                    )
                })
                .unzip();
            if src.len() > 4 {
                if let Some((m, _)) =
                    estimate_affine_partial_2d(&src, &dst, 3.0, 2000, 0.99, RANSAC_SEED)
                {
                    h = m;
                    h[0][2] *= self.downscale as f64;
                    h[1][2] *= self.downscale as f64;
                }
            }
        }
        self.prev = pyramid.map(|p| (p, keypoints));
        h
    }

    /// Forget the previous frame (ultralytics' `reset_params`).
    pub fn reset(&mut self) {
        self.prev = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Normal};

    fn gray_from(w: usize, h: usize, f: impl Fn(f64, f64) -> f64) -> Gray {
        let mut data = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                data.push(f(x as f64, y as f64).round().clamp(0.0, 255.0) as u8);
            }
        }
        Gray {
            width: w,
            height: h,
            data,
        }
    }

    /// The straightforward versions (per-pixel reflect-101 look-ups, as first written and checked
    /// against OpenCV) that the fast ones must reproduce bit for bit.
    mod reference {
        use super::super::*;

        fn at(g: &Gray, x: isize, y: isize) -> u8 {
            g.data[reflect101(y, g.height) * g.width + reflect101(x, g.width)]
        }

        pub fn min_eigen_response(g: &Gray) -> Vec<f32> {
            let (w, h) = (g.width, g.height);
            let px = |x: isize, y: isize| at(g, x, y) as f32;
            let scale = 1.0f32 / (4.0 * 3.0 * 255.0);
            let mut cov = vec![[0f32; 3]; w * h];
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let dx = (px(x + 1, y - 1) - px(x - 1, y - 1))
                        + 2.0 * (px(x + 1, y) - px(x - 1, y))
                        + (px(x + 1, y + 1) - px(x - 1, y + 1));
                    let dy = (px(x - 1, y + 1) - px(x - 1, y - 1))
                        + 2.0 * (px(x, y + 1) - px(x, y - 1))
                        + (px(x + 1, y + 1) - px(x + 1, y - 1));
                    let (dx, dy) = (dx * scale, dy * scale);
                    cov[y as usize * w + x as usize] = [dx * dx, dx * dy, dy * dy];
                }
            }
            let mut out = vec![0f32; w * h];
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let mut s = [0f32; 3];
                    for j in -1..=1 {
                        for i in -1..=1 {
                            let c = cov[reflect101(y + j, h) * w + reflect101(x + i, w)];
                            s[0] += c[0];
                            s[1] += c[1];
                            s[2] += c[2];
                        }
                    }
                    let (a, b, c) = (s[0] * 0.5, s[1], s[2] * 0.5);
                    out[y as usize * w + x as usize] = (a + c) - ((a - c) * (a - c) + b * b).sqrt();
                }
            }
            out
        }

        pub fn pyr_down(g: &Gray) -> Gray {
            const K: [i32; 5] = [1, 4, 6, 4, 1];
            let (w, h) = (g.width.div_ceil(2), g.height.div_ceil(2));
            let mut data = Vec::with_capacity(w * h);
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let mut s = 0i32;
                    for (j, kj) in K.iter().enumerate() {
                        for (i, ki) in K.iter().enumerate() {
                            s += kj
                                * ki
                                * at(g, 2 * x + i as isize - 2, 2 * y + j as isize - 2) as i32;
                        }
                    }
                    data.push(((s + 128) >> 8) as u8);
                }
            }
            Gray {
                width: w,
                height: h,
                data,
            }
        }

        /// The padded image and Scharr derivatives of one level, [image, ∂x, ∂y] per padded pixel.
        pub fn level(g: &Gray) -> Vec<[i32; 3]> {
            let (w, h) = (g.width, g.height);
            let stride = w + 2 * PAD;
            let px = |x: isize, y: isize| at(g, x, y) as i32;
            let mut out = vec![[0i32; 3]; stride * (h + 2 * PAD)];
            for y in 0..(h + 2 * PAD) as isize {
                for x in 0..stride as isize {
                    let (ix, iy) = (x - PAD as isize, y - PAD as isize);
                    let mut v = [px(ix, iy), 0, 0];
                    if (0..w as isize).contains(&ix) && (0..h as isize).contains(&iy) {
                        let t = |x: isize| {
                            let (u, c, d) = (px(x, iy - 1), px(x, iy), px(x, iy + 1));
                            ((u + d) * 3 + c * 10, d - u)
                        };
                        let (l, c, r) = (t(ix - 1), t(ix), t(ix + 1));
                        v[1] = r.0 - l.0;
                        v[2] = (l.1 + r.1) * 3 + c.1 * 10;
                    }
                    out[y as usize * stride + x as usize] = v;
                }
            }
            out
        }
    }

    fn noise(w: usize, h: usize, seed: u64) -> Gray {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Smooth structure plus noise, so that there are corners of every strength.
        let data = (0..w * h)
            .map(|i| {
                ((((i % w) / 5 + (i / w) / 7) % 2) as f64 * 120.0 + rng.gen_range(0.0..100.0)) as u8
            })
            .collect();
        Gray {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn fast_filters_equal_the_reference_ones_bit_for_bit() {
        for (k, &(w, h)) in [(1, 5), (2, 2), (7, 3), (37, 23), (64, 48), (161, 121)]
            .iter()
            .enumerate()
        {
            let g = noise(w, h, k as u64);
            let (ours, theirs) = (min_eigen_response(&g), reference::min_eigen_response(&g));
            assert!(
                ours.iter()
                    .zip(&theirs)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{w}×{h} eigenvalues"
            );
            assert_eq!(pyr_down(&g), reference::pyr_down(&g), "{w}×{h} pyrDown");
            let level = Level::new(&g, true);
            let expected = reference::level(&g);
            let got: Vec<[i32; 3]> = (0..expected.len())
                .map(|i| [level.img[i] as i32, level.dx[i] as i32, level.dy[i] as i32])
                .collect();
            assert_eq!(got, expected, "{w}×{h} level");
        }
    }

    #[test]
    fn shi_tomasi_finds_the_corners_of_a_square() {
        let g = gray_from(40, 40, |x, y| {
            if (12.0..=27.0).contains(&x) && (12.0..=27.0).contains(&y) {
                200.0
            } else {
                20.0
            }
        });
        let eig = min_eigen_response(&g);
        // Flat area and straight edge: one eigenvalue is zero.
        assert_eq!(eig[5 * 40 + 5], 0.0);
        assert!(
            eig[20 * 40 + 12].abs() < 1e-6,
            "edge response {}",
            eig[20 * 40 + 12]
        );
        assert!(eig[12 * 40 + 12] > 0.01);
        let c = good_features_to_track(
            &g,
            &FeatureParams {
                max_corners: 4,
                ..Default::default()
            },
        );
        assert_eq!(c.len(), 4);
        for corner in [[12.0, 12.0], [27.0, 12.0], [12.0, 27.0], [27.0, 27.0]] {
            let d = c
                .iter()
                .map(|p| ((p[0] - corner[0]).powi(2) + (p[1] - corner[1]).powi(2)).sqrt())
                .fold(f32::MAX, f32::min);
            assert!(d <= 1.5, "no detection near {corner:?}: {c:?}");
        }
    }

    #[test]
    fn lucas_kanade_recovers_a_subpixel_shift() {
        let f = |x: f64, y: f64| {
            128.0
                + 50.0 * (x / 6.0).sin() * (y / 8.0).cos()
                + 30.0 * ((x + 0.7 * y) / 11.0).sin()
                + 20.0 * (x / 23.0 - y / 17.0).cos()
        };
        let (sx, sy) = (2.35, -1.6);
        let a = gray_from(160, 120, f);
        let b = gray_from(160, 120, |x, y| f(x - sx, y - sy));
        let pts: Vec<[f32; 2]> = (0..6)
            .flat_map(|j| (0..8).map(move |i| [30.0 + i as f32 * 14.0, 25.0 + j as f32 * 14.0]))
            .collect();
        let (out, status) = lucas_kanade(&a, &b, &pts, 3);
        let mut errs: Vec<f64> = Vec::new();
        for k in 0..pts.len() {
            assert!(status[k]);
            errs.push(
                (((out[k][0] - pts[k][0]) as f64 - sx).powi(2)
                    + ((out[k][1] - pts[k][1]) as f64 - sy).powi(2))
                .sqrt(),
            );
        }
        errs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let median = errs[errs.len() / 2];
        assert!(
            median < 0.05,
            "median error {median}, max {}",
            errs.last().unwrap()
        );
    }

    #[test]
    fn ransac_recovers_a_similarity_among_outliers() {
        let (th, s, t) = (5f64.to_radians(), 1.02, [3.5, -2.25]);
        let m = [
            [s * th.cos(), -s * th.sin(), t[0]],
            [s * th.sin(), s * th.cos(), t[1]],
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.3).unwrap();
        let (mut src, mut dst, mut outlier) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..200 {
            let p = [rng.gen_range(0.0..320.0), rng.gen_range(0.0..240.0)];
            let mut q = [
                m[0][0] * p[0] + m[0][1] * p[1] + m[0][2],
                m[1][0] * p[0] + m[1][1] * p[1] + m[1][2],
            ];
            if k % 3 == 0 {
                q = [
                    q[0] + rng.gen_range(-60.0..60.0),
                    q[1] + rng.gen_range(-60.0..60.0),
                ];
                outlier.push(true);
            } else {
                q = [q[0] + noise.sample(&mut rng), q[1] + noise.sample(&mut rng)];
                outlier.push(false);
            }
            src.push(p);
            dst.push(q);
        }
        let (est, mask) = estimate_affine_partial_2d(&src, &dst, 3.0, 2000, 0.99, 1).unwrap();
        for r in 0..2 {
            for c in 0..2 {
                assert!((est[r][c] - m[r][c]).abs() < 2e-3, "{est:?} vs {m:?}");
            }
            assert!((est[r][2] - m[r][2]).abs() < 0.2, "{est:?} vs {m:?}");
        }
        let inliers_ok = (0..200)
            .filter(|&k| !outlier[k])
            .filter(|&k| mask[k])
            .count();
        assert!(inliers_ok >= 130, "{inliers_ok} of 134 true inliers kept");
        // Deterministic.
        assert_eq!(
            estimate_affine_partial_2d(&src, &dst, 3.0, 2000, 0.99, 1)
                .unwrap()
                .0,
            est
        );
    }

    #[test]
    fn first_frame_and_featureless_frames_give_identity() {
        let img = RgbImage::from_fn(64, 48, |x, y| {
            image::Rgb([
                ((x * 37 + y * 91) % 251) as u8,
                (x * 3) as u8,
                (y * 5) as u8,
            ])
        });
        let mut gmc = SparseOpticalFlow::new(2);
        assert_eq!(gmc.apply(&img), IDENTITY);
        let flat = RgbImage::from_pixel(64, 48, image::Rgb([90, 90, 90]));
        assert_eq!(gmc.apply(&flat), IDENTITY);
        // The flat frame had no corners, so the next one is handled as a first frame.
        assert_eq!(gmc.apply(&img), IDENTITY);
        let same = gmc.apply(&img);
        for r in 0..2 {
            for c in 0..3 {
                assert!((same[r][c] - IDENTITY[r][c]).abs() < 1e-6, "{same:?}");
            }
        }
    }
}
