//! `Procedural "RunProgram"`: helper programs that write RIB on request, with RISpec's
//! protocol. Each distinct program (its command line) is started once, in the scene's folder,
//! and kept running for the frame: per procedural the renderer writes one line
//! `detail datastring\n` to its standard input (`detail` = the bound's area in raster pixels)
//! and reads RIB from its standard output up to a `\377` byte. A program that does not answer
//! within the timeout is killed and reported.
//!
//! Running programs named by a scene is off unless both the scene asks for it
//! (`Option "reyes" "runprogram" 1`) and whoever runs the renderer allows it
//! (`reyes render --allow-run-program`): a downloaded RIB file must not run commands by itself.

use std::collections::HashMap;
use std::io::{Read, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::Duration;

/// Default wait for one answer.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(30);

/// Most RIB bytes one answer may hold (a runaway program cannot exhaust memory).
const MAX_ANSWER: usize = 256 << 20;

/// Why a RunProgram request gave no RIB.
#[derive(Debug, thiserror::Error)]
pub enum RunProgramError {
    /// The program could not be started.
    #[error("cannot start \"{program}\": {source}")]
    Start {
        /// Command line.
        program: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Writing the request or reading the answer failed (the program exited, say).
    #[error("\"{program}\": {what}")]
    Pipe {
        /// Command line.
        program: String,
        /// What went wrong.
        what: String,
    },
    /// No complete answer within the timeout; the program was killed.
    #[error("\"{program}\" gave no answer (ending in \\377) within {seconds} s; killed")]
    Timeout {
        /// Command line.
        program: String,
        /// The timeout.
        seconds: f32,
    },
    /// The program line is empty.
    #[error("RunProgram needs a program name")]
    NoProgram,
}

/// One running helper.
struct Helper {
    child: Child,
    stdin: Option<ChildStdin>,
    /// Answers (each the bytes before a `\377`), or the read error that ended the stream.
    answers: Receiver<Result<Vec<u8>, String>>,
}

impl Drop for Helper {
    fn drop(&mut self) {
        // Closing standard input is the protocol's "no more requests"; a program that then
        // lingers is killed rather than waited for.
        drop(self.stdin.take());
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The helpers started for a scene, by command line.
#[derive(Default)]
pub struct RunPrograms {
    running: HashMap<String, Helper>,
}

impl std::fmt::Debug for RunPrograms {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunPrograms").field("running", &self.running.keys().collect::<Vec<_>>()).finish()
    }
}

fn start(program: &str, cwd: &Path) -> Result<Helper, RunProgramError> {
    let mut words = program.split_whitespace();
    let name = words.next().ok_or(RunProgramError::NoProgram)?;
    // A name with a folder in it is the scene folder's; a bare name is looked up on PATH.
    let exe = if name.contains('/') && !Path::new(name).is_absolute() { cwd.join(name) } else { name.into() };
    let mut child = Command::new(exe)
        .args(words)
        .current_dir(cwd)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|source| RunProgramError::Start { program: program.into(), source })?;
    let stdin = child.stdin.take();
    let mut stdout = child.stdout.take().ok_or_else(|| RunProgramError::Pipe { program: program.into(), what: "no standard output".into() })?;
    let (tx, answers) = channel();
    // A reader thread, so a silent program can be timed out instead of blocking the parse.
    std::thread::spawn(move || {
        let mut answer = Vec::new();
        let mut buf = [0u8; 64 * 1024];
        loop {
            match stdout.read(&mut buf) {
                Ok(0) => {
                    let _ = tx.send(Err("the program exited before ending its answer with \\377".into()));
                    return;
                }
                Ok(n) => {
                    for &byte in &buf[..n] {
                        if byte == 0xFF {
                            if tx.send(Ok(std::mem::take(&mut answer))).is_err() {
                                return;
                            }
                        } else {
                            answer.push(byte);
                        }
                    }
                    if answer.len() > MAX_ANSWER {
                        let _ = tx.send(Err(format!("answer longer than {} MiB", MAX_ANSWER >> 20)));
                        return;
                    }
                }
                Err(e) => {
                    let _ = tx.send(Err(e.to_string()));
                    return;
                }
            }
        }
    });
    Ok(Helper { child, stdin, answers })
}

impl RunPrograms {
    /// Asks `program` (started in `cwd` on first use) for the RIB of one procedural.
    pub fn request(&mut self, program: &str, cwd: &Path, detail: f32, data: &str, timeout: Duration) -> Result<Vec<u8>, RunProgramError> {
        if !self.running.contains_key(program) {
            let helper = start(program, cwd)?;
            self.running.insert(program.to_string(), helper);
        }
        let pipe = |what: String| RunProgramError::Pipe { program: program.into(), what };
        let Some(helper) = self.running.get_mut(program) else { return Err(RunProgramError::NoProgram) };
        let line = format!("{detail} {data}\n");
        let written = match helper.stdin.as_mut() {
            Some(stdin) => stdin.write_all(line.as_bytes()).and_then(|()| stdin.flush()),
            None => Err(std::io::Error::other("standard input closed")),
        };
        let result = match written {
            Err(e) => Err(pipe(format!("writing the request: {e}"))),
            Ok(()) => match helper.answers.recv_timeout(timeout) {
                Ok(Ok(rib)) => return Ok(rib),
                Ok(Err(what)) => Err(pipe(what)),
                Err(RecvTimeoutError::Timeout) => Err(RunProgramError::Timeout { program: program.into(), seconds: timeout.as_secs_f32() }),
                Err(RecvTimeoutError::Disconnected) => Err(pipe("the program's output closed".into())),
            },
        };
        // A helper that failed once is not asked again in a half-known state: the next
        // request starts it afresh.
        self.running.remove(program);
        result
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn sh(script: &str) -> String {
        let dir = std::env::temp_dir().join(format!("reyes-runprogram-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("helper-{}.sh", script.len()));
        std::fs::write(&path, script).unwrap();
        format!("sh {}", path.display())
    }

    #[test]
    fn a_helper_answers_each_request_up_to_its_end_byte() {
        // Echoes the data string as a Sphere radius, once per request line.
        let program = sh("while read detail data; do printf 'Sphere %s -1 1 360\\n\\377' \"$data\"; done\n");
        let mut runs = RunPrograms::default();
        let cwd = std::env::temp_dir();
        let a = runs.request(&program, &cwd, 100.0, "2", DEFAULT_TIMEOUT).unwrap();
        let b = runs.request(&program, &cwd, 100.0, "3", DEFAULT_TIMEOUT).unwrap();
        assert_eq!(String::from_utf8(a).unwrap(), "Sphere 2 -1 1 360\n");
        assert_eq!(String::from_utf8(b).unwrap(), "Sphere 3 -1 1 360\n");
        assert_eq!(runs.running.len(), 1, "one process serves both requests");
    }

    #[test]
    fn a_silent_helper_times_out_and_a_missing_one_is_reported() {
        let program = sh("while read line; do sleep 5; done\n");
        let mut runs = RunPrograms::default();
        let cwd = std::env::temp_dir();
        let e = runs.request(&program, &cwd, 1.0, "x", Duration::from_millis(200)).unwrap_err();
        assert!(matches!(e, RunProgramError::Timeout { .. }), "{e}");
        assert!(runs.running.is_empty(), "the silent helper is dropped (killed)");
        let e = runs.request("./no-such-helper-program", &cwd, 1.0, "x", DEFAULT_TIMEOUT).unwrap_err();
        assert!(matches!(e, RunProgramError::Start { .. }), "{e}");
        let e = runs.request(&sh("exit 0\n"), &cwd, 1.0, "x", DEFAULT_TIMEOUT).unwrap_err();
        assert!(matches!(e, RunProgramError::Pipe { .. }), "{e}");
    }
}
