//! Frame ranges of a job: which frames of a multi-frame RIB it renders (`--frames 1-100`,
//! `1,3,5-9`, by their `FrameBegin` numbers), and the state of each of them.
//!
//! Each selected frame is its own task (a fresh scheduler and task epoch) whose buckets go to
//! every eligible worker. Frames that do not depend on each other's files are rendered side by
//! side ([`FramePlan::side_by_side`]); the others one after another. [`FramePlan`] is stored in
//! the job's record so a restarted master carries on with the unfinished frames.

use crate::error::MasterError;
use crate::store::StoredState;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// Most frame numbers a range may name (a typo like `1-1000000000` must not allocate forever).
pub const MAX_SELECTED_FRAMES: usize = 100_000;

/// Parses `1-100`, `1,3,5-9` or `7` into frame numbers (ascending, without repeats).
pub fn parse_frame_range(text: &str) -> Result<BTreeSet<i32>, MasterError> {
    let bad = |why: &str| MasterError::InvalidRequest(format!("bad frame range {text:?}: {why}"));
    let mut out = BTreeSet::new();
    for part in text.split(',').map(str::trim) {
        if part.is_empty() {
            return Err(bad("an empty item"));
        }
        // A leading '-' is a negative number, not a range: split at a '-' after the first char.
        let (lo, hi) = match part.char_indices().skip(1).find(|&(_, c)| c == '-') {
            Some((k, _)) => (&part[..k], &part[k + 1..]),
            None => (part, part),
        };
        let lo: i32 = lo.trim().parse().map_err(|_| bad(&format!("{:?} is not a frame number", lo.trim())))?;
        let hi: i32 = hi.trim().parse().map_err(|_| bad(&format!("{:?} is not a frame number", hi.trim())))?;
        if hi < lo {
            return Err(bad(&format!("{lo}-{hi} runs backwards")));
        }
        if (i64::from(hi) - i64::from(lo)) as usize + out.len() >= MAX_SELECTED_FRAMES {
            return Err(bad(&format!("more than {MAX_SELECTED_FRAMES} frames")));
        }
        out.extend(lo..=hi);
    }
    Ok(out)
}

/// The state of one frame of a job, as stored.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FrameRecord {
    /// Its `FrameBegin` number.
    pub number: i32,
    /// Index of the frame in the scene (file order).
    pub scene_index: u32,
    /// Buckets of the frame, once it was cut (0 before).
    pub buckets_total: u32,
    /// True once its images are written.
    pub done: bool,
    /// Files it wrote.
    pub outputs: Vec<String>,
}

/// The frames a job renders, in order.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FramePlan {
    /// One per frame to render. Empty in records of masters older than frame ranges: then the
    /// job renders every frame of its scene, by index.
    pub frames: Vec<FrameRecord>,
    /// The frames may be rendered side by side: none makes maps or textures (`MakeShadow`,
    /// `MakeTexture`...) or writes a depth map, so none reads a file another one writes. False in
    /// older records: one after another, as they were.
    pub side_by_side: bool,
}

impl FramePlan {
    /// The plan for a scene whose frames have these `FrameBegin` numbers (file order): the frames
    /// in `selected`, or all of them. Refuses a selection naming a frame the scene lacks.
    pub fn select(numbers: &[i32], selected: Option<&BTreeSet<i32>>) -> Result<FramePlan, MasterError> {
        let Some(selected) = selected else {
            return Ok(FramePlan {
                frames: numbers.iter().enumerate().map(|(k, &n)| FrameRecord { number: n, scene_index: k as u32, ..Default::default() }).collect(),
                side_by_side: false,
            });
        };
        let present: BTreeSet<i32> = numbers.iter().copied().collect();
        let missing: Vec<i32> = selected.difference(&present).copied().collect();
        if !missing.is_empty() {
            return Err(MasterError::InvalidRequest(format!(
                "the scene has no frame {} (its frames: {})",
                compact_numbers(&missing),
                compact_numbers(&present.iter().copied().collect::<Vec<_>>())
            )));
        }
        let frames =
            numbers.iter().enumerate().filter(|(_, n)| selected.contains(n)).map(|(k, &n)| FrameRecord { number: n, scene_index: k as u32, ..Default::default() }).collect();
        Ok(FramePlan { frames, side_by_side: false })
    }

    /// The scene index of the job's `position`-th frame (the position itself for old records).
    pub fn scene_index(&self, position: u32) -> u32 {
        self.frames.get(position as usize).map_or(position, |f| f.scene_index)
    }

    /// Records the cut of the `position`-th frame into buckets.
    pub fn cut(&mut self, position: u32, buckets: u32) {
        if let Some(f) = self.frames.get_mut(position as usize) {
            f.buckets_total = buckets;
        }
    }

    /// Records the `position`-th frame written.
    pub fn written(&mut self, position: u32, outputs: &[String]) {
        if let Some(f) = self.frames.get_mut(position as usize) {
            f.done = true;
            f.outputs = outputs.to_vec();
        }
    }

    /// Each frame's public view. `active`: the position and live bucket counts of each frame
    /// being rendered; `in_flight`: the positions being prepared, rendered or written. When the
    /// job failed, its first unfinished frame is the failed one.
    pub fn infos(&self, job_state: StoredState, active: &[(u32, u32, u32)], in_flight: &BTreeSet<u32>) -> Vec<reyes_proto::v1::FrameInfo> {
        let first_undone = self.frames.iter().position(|f| !f.done).map_or(u32::MAX, |k| k as u32);
        use reyes_proto::v1::JobState;
        self.frames
            .iter()
            .enumerate()
            .map(|(k, f)| {
                let k = k as u32;
                let live = active.iter().find(|(p, _, _)| *p == k);
                let state = if f.done {
                    JobState::Done
                } else if live.is_some() || (in_flight.contains(&k) && job_state == StoredState::Running) {
                    JobState::Running
                } else if k == first_undone && job_state == StoredState::Failed {
                    JobState::Failed
                } else if job_state == StoredState::Cancelled || job_state == StoredState::Failed {
                    JobState::Cancelled
                } else {
                    JobState::Queued
                };
                let (done, total) = match live {
                    Some(&(_, d, t)) => (d, t),
                    None if f.done => (f.buckets_total, f.buckets_total),
                    None => (0, f.buckets_total),
                };
                reyes_proto::v1::FrameInfo { number: f.number, state: state as i32, buckets_done: done, buckets_total: total, outputs: f.outputs.clone() }
            })
            .collect()
    }
}

/// `1-3,7` for [1, 2, 3, 7] (ascending input).
pub fn compact_numbers(numbers: &[i32]) -> String {
    let mut parts = Vec::new();
    let mut k = 0;
    while k < numbers.len() {
        let start = numbers[k];
        let mut end = start;
        while k + 1 < numbers.len() && numbers[k + 1] == end + 1 {
            k += 1;
            end = numbers[k];
        }
        parts.push(if start == end { start.to_string() } else { format!("{start}-{end}") });
        k += 1;
    }
    parts.join(",")
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    #[test]
    fn frame_ranges_take_lists_and_inclusive_spans() {
        assert_eq!(parse_frame_range("1-5").unwrap().into_iter().collect::<Vec<_>>(), vec![1, 2, 3, 4, 5]);
        assert_eq!(parse_frame_range("1,3,5-9").unwrap().into_iter().collect::<Vec<_>>(), vec![1, 3, 5, 6, 7, 8, 9]);
        assert_eq!(parse_frame_range(" 7 ").unwrap().into_iter().collect::<Vec<_>>(), vec![7]);
        assert_eq!(parse_frame_range("-2-1").unwrap().into_iter().collect::<Vec<_>>(), vec![-2, -1, 0, 1]);
        assert_eq!(parse_frame_range("3,1-3").unwrap().len(), 3, "repeats count once");
        for bad in ["", "1,", "a", "5-1", "1-x", "0-2000000000"] {
            assert!(parse_frame_range(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn a_selection_keeps_file_order_and_refuses_missing_frames() {
        let numbers = [10, 20, 30, 40];
        let plan = FramePlan::select(&numbers, Some(&parse_frame_range("20,40").unwrap())).unwrap();
        assert_eq!(plan.frames.iter().map(|f| (f.number, f.scene_index)).collect::<Vec<_>>(), vec![(20, 1), (40, 3)]);
        let all = FramePlan::select(&numbers, None).unwrap();
        assert_eq!(all.frames.len(), 4);
        let e = FramePlan::select(&numbers, Some(&parse_frame_range("1-2,20").unwrap())).unwrap_err().to_string();
        assert!(e.contains("no frame 1-2") && e.contains("10,20,30,40"), "{e}");
        assert_eq!(compact_numbers(&[1, 2, 3, 5, 7, 8]), "1-3,5,7-8");
    }

    #[test]
    fn frame_states_follow_the_job() {
        let mut plan = FramePlan::select(&[1, 2, 3], None).unwrap();
        plan.cut(0, 6);
        plan.written(0, &["a.0001.png".into()]);
        let infos = plan.infos(StoredState::Running, &[(1, 2, 6)], &BTreeSet::from([1]));
        let states: Vec<i32> = infos.iter().map(|f| f.state).collect();
        use reyes_proto::v1::JobState;
        assert_eq!(states, vec![JobState::Done as i32, JobState::Running as i32, JobState::Queued as i32]);
        assert_eq!((infos[0].buckets_done, infos[0].buckets_total), (6, 6));
        assert_eq!((infos[1].buckets_done, infos[1].buckets_total), (2, 6));
        // Side by side: two frames render at once, the second one being prepared.
        let both = plan.infos(StoredState::Running, &[(1, 2, 6)], &BTreeSet::from([1, 2]));
        assert_eq!(both[2].state, JobState::Running as i32);
        let failed = plan.infos(StoredState::Failed, &[], &BTreeSet::new());
        assert_eq!(failed[1].state, JobState::Failed as i32);
        assert_eq!(failed[2].state, JobState::Cancelled as i32);
    }
}
