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
//! derivatives, 14-bit fixed-point bilinear patches, reflect-101 borders, f32 sums). Differences
//! from OpenCV: RANSAC draws its samples from a fixed-seed ChaCha generator rather than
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
    fn at(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.width + x]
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

/// `cv2.cvtColor(COLOR_BGR2GRAY)` of the frame (ultralytics gets BGR frames; ours are RGB, so
/// R takes 0.299): Y = (4899 R + 9617 G + 1868 B + 2¹³) >> 14.
pub fn to_gray(rgb: &RgbImage) -> Gray {
    let data = rgb.pixels().map(|p| ((4899 * p[0] as u32 + 9617 * p[1] as u32 + 1868 * p[2] as u32 + 8192) >> 14) as u8).collect();
    Gray { width: rgb.width() as usize, height: rgb.height() as usize, data }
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
            for x in 0..w {
                let sum = g.at(2 * x, 2 * y) as u32 + g.at(2 * x + 1, 2 * y) as u32 + g.at(2 * x, 2 * y + 1) as u32 + g.at(2 * x + 1, 2 * y + 1) as u32;
                data.push(((sum + 2) >> 2) as u8);
            }
        }
    } else {
        let (fx, fy) = (g.width as f64 / w as f64, g.height as f64 / h as f64);
        for y in 0..h {
            let sy = ((y as f64 + 0.5) * fy - 0.5).max(0.0);
            let (y0, b) = (sy.floor() as usize, sy - sy.floor());
            let y1 = (y0 + 1).min(g.height - 1);
            for x in 0..w {
                let sx = ((x as f64 + 0.5) * fx - 0.5).max(0.0);
                let (x0, a) = (sx.floor() as usize, sx - sx.floor());
                let x1 = (x0 + 1).min(g.width - 1);
                let v = (1.0 - b) * ((1.0 - a) * g.at(x0, y0) as f64 + a * g.at(x1, y0) as f64) + b * ((1.0 - a) * g.at(x0, y1) as f64 + a * g.at(x1, y1) as f64);
                data.push(v.round().clamp(0.0, 255.0) as u8);
            }
        }
    }
    Gray { width: w, height: h, data }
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
        FeatureParams { max_corners: 400, quality_level: 0.01, min_distance: 0.0 }
    }
}

/// `cv2.cornerMinEigenVal(blockSize 3, ksize 3)`: per pixel the smaller eigenvalue of the
/// structure tensor summed over the 3×3 block, with OpenCV's scaling (1/(4·3·255) on the Sobel
/// derivatives) and reflect-101 borders.
pub fn min_eigen_response(g: &Gray) -> Vec<f32> {
    let (w, h) = (g.width, g.height);
    let px = |x: isize, y: isize| g.at(reflect101(x, w), reflect101(y, h)) as f32;
    let scale = 1.0f32 / (4.0 * 3.0 * 255.0);
    let mut cov = vec![[0f32; 3]; w * h];
    for y in 0..h as isize {
        for x in 0..w as isize {
            let dx = (px(x + 1, y - 1) - px(x - 1, y - 1)) + 2.0 * (px(x + 1, y) - px(x - 1, y)) + (px(x + 1, y + 1) - px(x - 1, y + 1));
            let dy = (px(x - 1, y + 1) - px(x - 1, y - 1)) + 2.0 * (px(x, y + 1) - px(x, y - 1)) + (px(x + 1, y + 1) - px(x + 1, y - 1));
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
        for x in 1..w - 1 {
            let v = eig[y * w + x];
            if v == 0.0 {
                continue;
            }
            let mut is_max = true;
            'n: for j in y - 1..=y + 1 {
                for i in x - 1..=x + 1 {
                    if eig[j * w + i] > v {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                cand.push(y * w + x);
            }
        }
    }
    cand.sort_by(|&a, &b| eig[b].partial_cmp(&eig[a]).unwrap().then(b.cmp(&a)));
    let limit = if p.max_corners == 0 { usize::MAX } else { p.max_corners };
    let mut out: Vec<[f32; 2]> = Vec::new();
    let md2 = p.min_distance * p.min_distance;
    for idx in cand {
        if out.len() >= limit {
            break;
        }
        let c = [(idx % w) as f32, (idx / w) as f32];
        if p.min_distance >= 1.0 && out.iter().any(|q| (q[0] - c[0]).powi(2) + (q[1] - c[1]).powi(2) < md2) {
            continue;
        }
        out.push(c);
    }
    out
}

/// `cv2.pyrDown`: 5×5 binomial filter [1 4 6 4 1]²/256, reflect-101, every second pixel,
/// size ((w+1)/2, (h+1)/2), integer rounding.
fn pyr_down(g: &Gray) -> Gray {
    const K: [i32; 5] = [1, 4, 6, 4, 1];
    let (w, h) = ((g.width + 1) / 2, (g.height + 1) / 2);
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let mut s = 0i32;
            for (j, kj) in K.iter().enumerate() {
                let sy = reflect101(2 * y as isize + j as isize - 2, g.height);
                for (i, ki) in K.iter().enumerate() {
                    let sx = reflect101(2 * x as isize + i as isize - 2, g.width);
                    s += kj * ki * g.at(sx, sy) as i32;
                }
            }
            data.push(((s + 128) >> 8) as u8);
        }
    }
    Gray { width: w, height: h, data }
}

/// Padding (pixels) around each pyramid level, ≥ the window size plus one for interpolation.
const PAD: usize = 22;
const WIN: usize = 21;

/// One pyramid level padded by `PAD` on every side: the image reflect-101, and its Scharr
/// derivatives (OpenCV's `calcSharrDeriv`, unnormalised i16) zero outside the image.
struct Level {
    w: usize,
    h: usize,
    stride: usize,
    img: Vec<i32>,
    deriv: Vec<[i32; 2]>,
}

impl Level {
    fn new(g: &Gray, with_deriv: bool) -> Self {
        let (w, h) = (g.width, g.height);
        let stride = w + 2 * PAD;
        let mut img = vec![0i32; stride * (h + 2 * PAD)];
        for y in 0..h + 2 * PAD {
            for x in 0..stride {
                img[y * stride + x] = g.at(reflect101(x as isize - PAD as isize, w), reflect101(y as isize - PAD as isize, h)) as i32;
            }
        }
        let mut deriv = Vec::new();
        if with_deriv {
            deriv = vec![[0i32; 2]; stride * (h + 2 * PAD)];
            let px = |x: isize, y: isize| g.at(reflect101(x, w), reflect101(y, h)) as i32;
            for y in 0..h as isize {
                // Vertical pass: t0 = 3(up + down) + 10·centre, t1 = down − up; then horizontal.
                let t = |x: isize| {
                    let (u, c, d) = (px(x, y - 1), px(x, y), px(x, y + 1));
                    ((u + d) * 3 + c * 10, d - u)
                };
                for x in 0..w as isize {
                    let (l, c, r) = (t(x - 1), t(x), t(x + 1));
                    deriv[(y as usize + PAD) * stride + x as usize + PAD] = [r.0 - l.0, (l.1 + r.1) * 3 + c.1 * 10];
                }
            }
        }
        Level { w, h, stride, img, deriv }
    }
}

fn pyramid(g: &Gray, max_level: usize, with_deriv: bool) -> Vec<Level> {
    // buildOpticalFlowPyramid stops before a level whose side would be ≤ the window size.
    let mut levels = vec![Level::new(g, with_deriv)];
    let mut cur = g.clone();
    for _ in 0..max_level {
        let (nw, nh) = ((cur.width + 1) / 2, (cur.height + 1) / 2);
        if nw <= WIN || nh <= WIN {
            break;
        }
        cur = pyr_down(&cur);
        levels.push(Level::new(&cur, with_deriv));
    }
    levels
}

#[inline]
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

/// `cv2.calcOpticalFlowPyrLK(prev, next, pts, None)` with the default 21×21 window, maxLevel 3,
/// criteria (COUNT|EPS, 30, 0.01), minEigThreshold 1e-4: the tracked points and their status.
pub fn lucas_kanade(prev: &Gray, next: &Gray, pts: &[[f32; 2]], max_level: usize) -> (Vec<[f32; 2]>, Vec<bool>) {
    let pp = pyramid(prev, max_level, true);
    let np = pyramid(next, max_level, false);
    let levels = pp.len().min(np.len());
    let half = (WIN as f32 - 1.0) * 0.5;
    let mut out = pts.to_vec();
    let mut status = vec![true; pts.len()];
    let mut ival = vec![0i32; WIN * WIN];
    let mut dval = vec![[0i32; 2]; WIN * WIN];
    for (k, p) in pts.iter().enumerate() {
        for level in (0..levels).rev() {
            let (li, lj) = (&pp[level], &np[level]);
            let sc = 1.0 / (1u32 << level) as f32;
            let mut prev_pt = [p[0] * sc, p[1] * sc];
            let mut next_pt = if level == levels - 1 { prev_pt } else { [out[k][0] * 2.0, out[k][1] * 2.0] };
            out[k] = next_pt;
            prev_pt = [prev_pt[0] - half, prev_pt[1] - half];
            let ip = [prev_pt[0].floor() as isize, prev_pt[1].floor() as isize];
            let wn = WIN as isize;
            if ip[0] < -wn || ip[0] >= li.w as isize || ip[1] < -wn || ip[1] >= li.h as isize {
                if level == 0 {
                    status[k] = false;
                }
                continue;
            }
            let wt = weights(prev_pt[0] - ip[0] as f32, prev_pt[1] - ip[1] as f32);
            let (mut a11, mut a12, mut a22) = (0f32, 0f32, 0f32);
            for y in 0..WIN {
                let base = (ip[1] + PAD as isize + y as isize) as usize * li.stride + (ip[0] + PAD as isize) as usize;
                for x in 0..WIN {
                    let o = base + x;
                    let s = li.stride;
                    ival[y * WIN + x] = descale(li.img[o] * wt[0] + li.img[o + 1] * wt[1] + li.img[o + s] * wt[2] + li.img[o + s + 1] * wt[3], 9);
                    let d = |c: usize| descale(li.deriv[o][c] * wt[0] + li.deriv[o + 1][c] * wt[1] + li.deriv[o + s][c] * wt[2] + li.deriv[o + s + 1][c] * wt[3], 14);
                    let (ix, iy) = (d(0), d(1));
                    dval[y * WIN + x] = [ix, iy];
                    a11 += (ix * ix) as f32;
                    a12 += (ix * iy) as f32;
                    a22 += (iy * iy) as f32;
                }
            }
            let flt = 1.0 / (1u32 << 20) as f32;
            let (a11, a12, a22) = (a11 * flt, a12 * flt, a22 * flt);
            let det = a11 * a22 - a12 * a12;
            let min_eig = (a22 + a11 - ((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12).sqrt()) / (2 * WIN * WIN) as f32;
            if min_eig < 1e-4 || det < f32::EPSILON {
                if level == 0 {
                    status[k] = false;
                }
                continue;
            }
            let inv = 1.0 / det;
            next_pt = [next_pt[0] - half, next_pt[1] - half];
            let mut prev_delta = [0f32; 2];
            for j in 0..30 {
                let inx = [next_pt[0].floor() as isize, next_pt[1].floor() as isize];
                if inx[0] < -wn || inx[0] >= lj.w as isize || inx[1] < -wn || inx[1] >= lj.h as isize {
                    if level == 0 {
                        status[k] = false;
                    }
                    break;
                }
                let wt = weights(next_pt[0] - inx[0] as f32, next_pt[1] - inx[1] as f32);
                let (mut b1, mut b2) = (0f32, 0f32);
                for y in 0..WIN {
                    let base = (inx[1] + PAD as isize + y as isize) as usize * lj.stride + (inx[0] + PAD as isize) as usize;
                    for x in 0..WIN {
                        let o = base + x;
                        let s = lj.stride;
                        let jv = descale(lj.img[o] * wt[0] + lj.img[o + 1] * wt[1] + lj.img[o + s] * wt[2] + lj.img[o + s + 1] * wt[3], 9);
                        let diff = jv - ival[y * WIN + x];
                        let d = dval[y * WIN + x];
                        b1 += (diff * d[0]) as f32;
                        b2 += (diff * d[1]) as f32;
                    }
                }
                let (b1, b2) = (b1 * flt, b2 * flt);
                let delta = [(a12 * b2 - a22 * b1) * inv, (a12 * b1 - a11 * b2) * inv];
                next_pt = [next_pt[0] + delta[0], next_pt[1] + delta[1]];
                out[k] = [next_pt[0] + half, next_pt[1] + half];
                if delta[0] * delta[0] + delta[1] * delta[1] <= 0.01 * 0.01 {
                    break;
                }
                if j > 0 && (delta[0] + prev_delta[0]).abs() < 0.01 && (delta[1] + prev_delta[1]).abs() < 0.01 {
                    out[k] = [out[k][0] - delta[0] * 0.5, out[k][1] - delta[1] * 0.5];
                    break;
                }
                prev_delta = delta;
            }
        }
    }
    (out, status)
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
    Some([[a, -b, qm[0] - (a * pm[0] - b * pm[1])], [b, a, qm[1] - (b * pm[0] + a * pm[1])]])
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
pub fn estimate_affine_partial_2d(src: &[[f64; 2]], dst: &[[f64; 2]], threshold: f64, max_iters: usize, confidence: f64, seed: u64) -> Option<([[f64; 3]; 2], Vec<bool>)> {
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
    let (s, d): (Vec<_>, Vec<_>) = (0..n).filter(|&k| best_mask[k]).map(|k| (src[k], dst[k])).unzip();
    fit_similarity(&s, &d).map(|m| (m, best_mask))
}

/// ultralytics' `GMC(method="sparseOptFlow", downscale)`.
pub struct SparseOpticalFlow {
    downscale: u32,
    pub features: FeatureParams,
    prev: Option<(Gray, Vec<[f32; 2]>)>,
}

const IDENTITY: [[f64; 3]; 2] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
const RANSAC_SEED: u64 = 0x6d6f_7469_6f6e;

impl SparseOpticalFlow {
    pub fn new(downscale: u32) -> Self {
        SparseOpticalFlow { downscale: downscale.max(1), features: FeatureParams::default(), prev: None }
    }

    /// The 2×3 affine warp [[a, b, tx], [c, d, ty]] taking the previous frame's pixel coordinates to
    /// this frame's (identity for the first frame or when it cannot be estimated).
    pub fn apply(&mut self, rgb: &RgbImage) -> [[f64; 3]; 2] {
        let frame = downscale(&to_gray(rgb), self.downscale);
        let keypoints = good_features_to_track(&frame, &self.features);
        let mut h = IDENTITY;
        // `prevKeyPoints is None` in ultralytics when goodFeaturesToTrack found no corner.
        let prev = self.prev.take().filter(|(_, k)| !k.is_empty());
        if let Some((prev_frame, prev_pts)) = prev {
            let (tracked, status) = lucas_kanade(&prev_frame, &frame, &prev_pts, 3);
            let (src, dst): (Vec<[f64; 2]>, Vec<[f64; 2]>) =
                (0..prev_pts.len()).filter(|&k| status[k]).map(|k| ([prev_pts[k][0] as f64, prev_pts[k][1] as f64], [tracked[k][0] as f64, tracked[k][1] as f64])).unzip();
            if src.len() > 4 {
                if let Some((m, _)) = estimate_affine_partial_2d(&src, &dst, 3.0, 2000, 0.99, RANSAC_SEED) {
                    h = m;
                    h[0][2] *= self.downscale as f64;
                    h[1][2] *= self.downscale as f64;
                }
            }
        }
        self.prev = Some((frame, keypoints));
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
        Gray { width: w, height: h, data }
    }

    #[test]
    fn shi_tomasi_finds_the_corners_of_a_square() {
        let g = gray_from(40, 40, |x, y| if (12.0..=27.0).contains(&x) && (12.0..=27.0).contains(&y) { 200.0 } else { 20.0 });
        let eig = min_eigen_response(&g);
        // Flat area and straight edge: one eigenvalue is zero.
        assert_eq!(eig[5 * 40 + 5], 0.0);
        assert!(eig[20 * 40 + 12].abs() < 1e-6, "edge response {}", eig[20 * 40 + 12]);
        assert!(eig[12 * 40 + 12] > 0.01);
        let c = good_features_to_track(&g, &FeatureParams { max_corners: 4, ..Default::default() });
        assert_eq!(c.len(), 4);
        for corner in [[12.0, 12.0], [27.0, 12.0], [12.0, 27.0], [27.0, 27.0]] {
            let d = c.iter().map(|p| ((p[0] - corner[0]).powi(2) + (p[1] - corner[1]).powi(2)).sqrt()).fold(f32::MAX, f32::min);
            assert!(d <= 1.5, "no detection near {corner:?}: {c:?}");
        }
    }

    #[test]
    fn lucas_kanade_recovers_a_subpixel_shift() {
        let f = |x: f64, y: f64| 128.0 + 50.0 * (x / 6.0).sin() * (y / 8.0).cos() + 30.0 * ((x + 0.7 * y) / 11.0).sin() + 20.0 * (x / 23.0 - y / 17.0).cos();
        let (sx, sy) = (2.35, -1.6);
        let a = gray_from(160, 120, f);
        let b = gray_from(160, 120, |x, y| f(x - sx, y - sy));
        let pts: Vec<[f32; 2]> = (0..6).flat_map(|j| (0..8).map(move |i| [30.0 + i as f32 * 14.0, 25.0 + j as f32 * 14.0])).collect();
        let (out, status) = lucas_kanade(&a, &b, &pts, 3);
        let mut errs: Vec<f64> = Vec::new();
        for k in 0..pts.len() {
            assert!(status[k]);
            errs.push((((out[k][0] - pts[k][0]) as f64 - sx).powi(2) + ((out[k][1] - pts[k][1]) as f64 - sy).powi(2)).sqrt());
        }
        errs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let median = errs[errs.len() / 2];
        assert!(median < 0.05, "median error {median}, max {}", errs.last().unwrap());
    }

    #[test]
    fn ransac_recovers_a_similarity_among_outliers() {
        let (th, s, t) = (5f64.to_radians(), 1.02, [3.5, -2.25]);
        let m = [[s * th.cos(), -s * th.sin(), t[0]], [s * th.sin(), s * th.cos(), t[1]]];
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.3).unwrap();
        let (mut src, mut dst, mut outlier) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..200 {
            let p = [rng.gen_range(0.0..320.0), rng.gen_range(0.0..240.0)];
            let mut q = [m[0][0] * p[0] + m[0][1] * p[1] + m[0][2], m[1][0] * p[0] + m[1][1] * p[1] + m[1][2]];
            if k % 3 == 0 {
                q = [q[0] + rng.gen_range(-60.0..60.0), q[1] + rng.gen_range(-60.0..60.0)];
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
        let inliers_ok = (0..200).filter(|&k| !outlier[k]).filter(|&k| mask[k]).count();
        assert!(inliers_ok >= 130, "{inliers_ok} of 134 true inliers kept");
        // Deterministic.
        assert_eq!(estimate_affine_partial_2d(&src, &dst, 3.0, 2000, 0.99, 1).unwrap().0, est);
    }

    #[test]
    fn first_frame_and_featureless_frames_give_identity() {
        let img = RgbImage::from_fn(64, 48, |x, y| image::Rgb([((x * 37 + y * 91) % 251) as u8, (x * 3) as u8, (y * 5) as u8]));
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
