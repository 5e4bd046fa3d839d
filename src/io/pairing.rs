//! Pairs colour and depth frames by header stamp: each colour frame takes the depth frame
//! nearest in stamp within a tolerance. Frames arrive in log-time order with jitter, so a colour
//! frame waits until a depth stamp beyond its tolerance window has been seen (or the stream
//! ends, or it has waited longer than `max_wait`); whatever cannot be paired is reported with
//! its reason, never dropped silently.

use std::collections::VecDeque;

/// Why a frame was not paired.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Unpaired {
    /// A colour frame with no depth frame within the tolerance.
    ColorWithoutDepth,
    /// A depth frame no colour frame took.
    DepthWithoutColor,
}

pub enum Paired<C, D> {
    Pair { color: C, depth: D },
    Unpaired(Unpaired),
}

pub struct Pairer<C, D> {
    tolerance: u64,
    max_wait: u64,
    colors: VecDeque<(u64, C)>,
    depths: VecDeque<(u64, D)>,
    latest_depth: Option<u64>,
    latest_color: Option<u64>,
}

impl<C, D> Pairer<C, D> {
    /// `tolerance` and `max_wait` in the stamps' unit (ns).
    pub fn new(tolerance: u64, max_wait: u64) -> Self {
        Pairer {
            tolerance,
            max_wait,
            colors: VecDeque::new(),
            depths: VecDeque::new(),
            latest_depth: None,
            latest_color: None,
        }
    }

    pub fn push_color(&mut self, stamp: u64, color: C, out: &mut Vec<Paired<C, D>>) {
        self.latest_color = Some(self.latest_color.map_or(stamp, |l| l.max(stamp)));
        let at = self.colors.partition_point(|(s, _)| *s <= stamp);
        self.colors.insert(at, (stamp, color));
        self.drain(false, out);
    }

    pub fn push_depth(&mut self, stamp: u64, depth: D, out: &mut Vec<Paired<C, D>>) {
        self.latest_depth = Some(self.latest_depth.map_or(stamp, |l| l.max(stamp)));
        let at = self.depths.partition_point(|(s, _)| *s <= stamp);
        self.depths.insert(at, (stamp, depth));
        self.drain(false, out);
    }

    /// The stream ended: pairs what can be paired and reports the rest.
    pub fn finish(&mut self, out: &mut Vec<Paired<C, D>>) {
        self.drain(true, out);
        for _ in self.depths.drain(..) {
            out.push(Paired::Unpaired(Unpaired::DepthWithoutColor));
        }
    }

    fn drain(&mut self, finished: bool, out: &mut Vec<Paired<C, D>>) {
        while let Some(&(stamp, _)) = self.colors.front() {
            let window_closed = self
                .latest_depth
                .is_some_and(|d| d > stamp + self.tolerance);
            let waited_too_long = self.latest_color.is_some_and(|c| c > stamp + self.max_wait);
            if !(finished || window_closed || waited_too_long) {
                break;
            }
            let (_, color) = self.colors.pop_front().expect("front exists");
            let nearest = self
                .depths
                .iter()
                .enumerate()
                .map(|(i, (d, _))| (i, d.abs_diff(stamp)))
                .filter(|&(_, gap)| gap <= self.tolerance)
                .min_by_key(|&(_, gap)| gap)
                .map(|(i, _)| i);
            match nearest {
                Some(i) => {
                    // Older depth frames are farther from every later colour frame: unpaired.
                    for _ in 0..i {
                        self.depths.pop_front();
                        out.push(Paired::Unpaired(Unpaired::DepthWithoutColor));
                    }
                    let (_, depth) = self.depths.pop_front().expect("index in range");
                    out.push(Paired::Pair { color, depth });
                }
                None => out.push(Paired::Unpaired(Unpaired::ColorWithoutDepth)),
            }
        }
        // Depth frames too old for any colour frame still to come.
        let horizon = self.colors.front().map(|c| c.0).or(self.latest_color);
        while let (Some(&(d, _)), Some(h)) = (self.depths.front(), horizon) {
            if d + self.tolerance >= h {
                break;
            }
            self.depths.pop_front();
            out.push(Paired::Unpaired(Unpaired::DepthWithoutColor));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn run(events: &[(bool, u64)], tolerance: u64) -> (Vec<(u64, u64)>, usize, usize) {
        let mut p: Pairer<u64, u64> = Pairer::new(tolerance, 1000 * MS);
        let mut out = Vec::new();
        for &(is_color, stamp) in events {
            if is_color {
                p.push_color(stamp, stamp, &mut out);
            } else {
                p.push_depth(stamp, stamp, &mut out);
            }
        }
        p.finish(&mut out);
        let mut pairs = Vec::new();
        let (mut lone_color, mut lone_depth) = (0, 0);
        for o in out {
            match o {
                Paired::Pair { color, depth } => pairs.push((color, depth)),
                Paired::Unpaired(Unpaired::ColorWithoutDepth) => lone_color += 1,
                Paired::Unpaired(Unpaired::DepthWithoutColor) => lone_depth += 1,
            }
        }
        (pairs, lone_color, lone_depth)
    }

    #[test]
    fn jittered_30_hz_streams_pair_one_to_one() {
        // Depth stamps 0–6 ms after colour, arriving in either order.
        let mut events = Vec::new();
        for k in 0..100u64 {
            let c = k * 33 * MS;
            let d = c + (k * 5 % 7) * MS;
            if k % 3 == 0 {
                events.extend([(false, d), (true, c)]);
            } else {
                events.extend([(true, c), (false, d)]);
            }
        }
        let (pairs, lc, ld) = run(&events, 10 * MS);
        assert_eq!((pairs.len(), lc, ld), (100, 0, 0));
        assert!(pairs.iter().all(|(c, d)| d - c <= 6 * MS));
    }

    #[test]
    fn the_nearest_depth_wins_and_the_rest_are_counted() {
        // Colour at 100 ms; depth at 92, 99 and 140 ms; tolerance 10 ms.
        let events = [
            (false, 92 * MS),
            (true, 100 * MS),
            (false, 99 * MS),
            (false, 140 * MS),
        ];
        let (pairs, lc, ld) = run(&events, 10 * MS);
        assert_eq!(pairs, vec![(100 * MS, 99 * MS)]);
        assert_eq!((lc, ld), (0, 2));
    }

    #[test]
    fn a_dropped_depth_frame_leaves_its_colour_frame_unpaired() {
        let events = [
            (true, 0),
            (false, MS),
            (true, 33 * MS),
            (true, 66 * MS),
            (false, 67 * MS),
        ];
        let (pairs, lc, ld) = run(&events, 10 * MS);
        assert_eq!(pairs, vec![(0, MS), (66 * MS, 67 * MS)]);
        assert_eq!((lc, ld), (1, 0));
    }

    #[test]
    fn without_any_depth_colour_frames_do_not_pile_up() {
        let mut p: Pairer<u64, u64> = Pairer::new(10 * MS, 500 * MS);
        let mut out = Vec::new();
        for k in 0..100u64 {
            p.push_color(k * 33 * MS, k, &mut out);
        }
        assert!(
            p.colors.len() <= 17,
            "{} colour frames waiting",
            p.colors.len()
        );
        assert!(out
            .iter()
            .all(|o| matches!(o, Paired::Unpaired(Unpaired::ColorWithoutDepth))));
    }
}
