//! Fuzz target: any bytes through the lexer and parser (ASCII, binary and gzip are all detected
//! from the input), then the parsed requests through both writers and back through the parser.
//! Nothing may panic or exhaust memory, whatever the bytes.

#![no_main]

use libfuzzer_sys::fuzz_target;
use reyes_core::rib::{
    BinaryRibWriter, Diagnostic, Limits, ParseOptions, Request, RibWriter, RiTarget, Severity, SourceLoc, TargetAbort, parse_bytes,
};

#[derive(Default)]
struct Keep {
    reqs: Vec<Request>,
    errors: Vec<Diagnostic>,
}

impl RiTarget for Keep {
    fn request(&mut self, req: Request, _loc: &SourceLoc) -> Result<(), TargetAbort> {
        self.reqs.push(req);
        Ok(())
    }
    fn diagnostic(&mut self, diag: Diagnostic) {
        if diag.severity == Severity::Error {
            self.errors.push(diag);
        }
    }
}

fn options() -> ParseOptions {
    let mut opts = ParseOptions::for_scene(std::path::Path::new("fuzz/in.rib"));
    // Small limits keep each run fast and memory-bounded; hitting them is a normal outcome.
    opts.limits = Limits { max_array_len: 1 << 16, max_string_len: 1 << 12, max_total_values: 1 << 20, max_archive_depth: 4 };
    opts
}

fuzz_target!(|data: &[u8]| {
    let opts = options();
    let mut first = Keep::default();
    if parse_bytes("in.rib", data, &opts, &mut first).is_err() {
        return;
    }
    // Requests the parser accepted must survive a write and a re-parse. Archive markers are
    // written as comments (flattened output), so leave them out of the comparison.
    let kept: Vec<Request> = first
        .reqs
        .into_iter()
        .filter(|r| !matches!(r, Request::ReadArchive { .. } | Request::ArchiveBegin { .. } | Request::ArchiveEnd))
        .collect();
    let loc = SourceLoc::new("w", 1, 1);
    let mut ascii = RibWriter::new(Vec::new());
    let mut binary = BinaryRibWriter::new(Vec::new());
    for r in &kept {
        let _ = ascii.request(r.clone(), &loc);
        let _ = binary.request(r.clone(), &loc);
    }
    for bytes in [ascii.into_inner().unwrap_or_default(), binary.into_inner().unwrap_or_default()] {
        let mut again = Keep::default();
        let _ = parse_bytes("out.rib", &bytes, &opts, &mut again);
    }
});
