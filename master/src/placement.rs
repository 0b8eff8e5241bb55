//! Where and when a job may run: worker tags and pools (`reyes worker --tags big,linux`,
//! `reyes submit --requires big`) and job dependencies (`reyes submit --after job-3`).
//!
//! A job runs only on workers that have every tag it requires; while no connected worker does,
//! it stays queued and says so. A job with dependencies waits until every one of them is done,
//! and fails, naming it, when one fails or is cancelled.

use crate::error::MasterError;
use crate::store::StoredState;
use serde::{Deserialize, Serialize};

/// Longest tag.
pub const MAX_TAG_LEN: usize = 64;
/// Most tags a worker offers or a job requires.
pub const MAX_TAGS: usize = 32;
/// Most dependencies of a job.
pub const MAX_DEPENDENCIES: usize = 256;

/// A job's placement rules, as stored.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Placement {
    /// Worker tags the job needs (all of them).
    pub requires: Vec<String>,
    /// Jobs that must be done first.
    pub after: Vec<String>,
}

/// Checks and normalises tags (trimmed, sorted, no repeats): letters, digits, `_`, `-`, `.`,
/// `:` and `=`, at most [`MAX_TAG_LEN`] bytes, at most [`MAX_TAGS`]. `what` names them in errors.
pub fn clean_tags(tags: &[String], what: &str) -> Result<Vec<String>, MasterError> {
    let mut out: Vec<String> = Vec::new();
    for t in tags.iter().flat_map(|t| t.split(',')).map(str::trim).filter(|t| !t.is_empty()) {
        if t.len() > MAX_TAG_LEN || !t.chars().all(|c| c.is_ascii_alphanumeric() || "_-.:=".contains(c)) {
            return Err(MasterError::InvalidRequest(format!("bad {what} {t:?}: use letters, digits and _-.:= (at most {MAX_TAG_LEN})")));
        }
        out.push(t.to_string());
    }
    out.sort();
    out.dedup();
    if out.len() > MAX_TAGS {
        return Err(MasterError::InvalidRequest(format!("more than {MAX_TAGS} {what}s")));
    }
    Ok(out)
}

/// True when a worker with `offered` tags may render a job requiring `required`.
pub fn meets(offered: &[String], required: &[String]) -> bool {
    required.iter().all(|r| offered.contains(r))
}

/// What holds a job back because of its dependencies.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DependencyState {
    /// Every dependency is done.
    Ready,
    /// These are not done yet.
    Waiting(Vec<String>),
    /// This one failed, was cancelled or no longer exists: the job cannot run.
    Broken(String),
}

/// The dependency state of a job given each dependency's state (`None`: unknown id).
pub fn dependency_state<'a>(deps: impl IntoIterator<Item = (&'a str, Option<StoredState>)>) -> DependencyState {
    let mut waiting = Vec::new();
    for (id, state) in deps {
        match state {
            Some(StoredState::Done) => {}
            Some(StoredState::Failed) => return DependencyState::Broken(format!("job {id}, which it runs after, failed")),
            Some(StoredState::Cancelled) => return DependencyState::Broken(format!("job {id}, which it runs after, was cancelled")),
            None => return DependencyState::Broken(format!("job {id}, which it runs after, no longer exists")),
            Some(StoredState::Queued | StoredState::Running) => waiting.push(id.to_string()),
        }
    }
    if waiting.is_empty() { DependencyState::Ready } else { DependencyState::Waiting(waiting) }
}

/// Why a job that requires `required` cannot get a worker, given the connected workers' tags
/// (`None` when at least one connected, non-draining worker has them all).
pub fn no_worker_reason<'a>(required: &[String], workers: impl IntoIterator<Item = &'a [String]>) -> Option<String> {
    let mut n = 0;
    for offered in workers {
        if meets(offered, required) {
            return None;
        }
        n += 1;
    }
    let which = if required.is_empty() { "any worker".to_string() } else { format!("a worker tagged {}", required.join(",")) };
    Some(match n {
        0 => format!("waiting for {which}: no worker is connected"),
        1 => format!("waiting for {which}: the connected worker lacks the tags"),
        n => format!("waiting for {which}: none of the {n} connected workers has every tag"),
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests: a failed unwrap is a failed test
mod tests {
    use super::*;

    fn v(xs: &[&str]) -> Vec<String> {
        xs.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn tags_are_normalised_and_bad_ones_refused() {
        assert_eq!(clean_tags(&v(&["linux", "big,gpu", " big "]), "tag").unwrap(), v(&["big", "gpu", "linux"]));
        assert!(clean_tags(&v(&["has space"]), "tag").is_err());
        assert!(clean_tags(&v(&["a/b"]), "tag").is_err());
        assert!(clean_tags(&["x".repeat(65)], "tag").is_err());
        assert!(clean_tags(&v(&[""]), "tag").unwrap().is_empty());
    }

    #[test]
    fn a_worker_meets_a_job_when_it_has_every_required_tag() {
        assert!(meets(&v(&["big", "linux"]), &v(&["big"])));
        assert!(meets(&v(&[]), &v(&[])));
        assert!(!meets(&v(&["linux"]), &v(&["big", "linux"])));
    }

    #[test]
    fn dependencies_wait_then_break_on_the_first_failure() {
        use StoredState::*;
        assert_eq!(dependency_state([("job-1", Some(Done))]), DependencyState::Ready);
        assert_eq!(dependency_state([("job-1", Some(Done)), ("job-2", Some(Running))]), DependencyState::Waiting(v(&["job-2"])));
        assert!(matches!(dependency_state([("job-2", Some(Queued)), ("job-3", Some(Cancelled))]), DependencyState::Broken(m) if m.contains("job-3") && m.contains("cancelled")));
        assert!(matches!(dependency_state([("job-4", None)]), DependencyState::Broken(m) if m.contains("job-4")));
    }

    #[test]
    fn the_reason_says_what_is_missing() {
        let need = v(&["big"]);
        assert_eq!(no_worker_reason(&need, [v(&["big"]).as_slice()]), None);
        let r = no_worker_reason(&need, [v(&["small"]).as_slice(), v(&[]).as_slice()]).unwrap();
        assert!(r.contains("tagged big") && r.contains("2 connected"), "{r}");
        assert!(no_worker_reason(&need, std::iter::empty()).unwrap().contains("no worker is connected"));
    }
}
