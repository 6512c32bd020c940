//! Bad input, tried hard: mutated copies of every shipped scene (numbers made huge, negative, zero
//! or not numbers, lines dropped or repeated, names swapped, text cut short) never panic the
//! loader, and every rejection says where: a line, or the field.

use silt_scene::parse;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A small deterministic generator (no RNG dependency).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        self.0 >> 33
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const REPLACEMENTS: [&str; 14] =
    ["-1.0", "0.0", "-0.0", "1e300", "-1e300", "1e-300", "NaN", "inf", "\"text\"", "()", "[]", "true", "7", "None"];

/// Byte ranges of the number literals of `text`.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = (b[i].is_ascii_digit() || (b[i] == b'-' && i + 1 < b.len() && b[i + 1].is_ascii_digit()))
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'));
        if starts {
            let s = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_digit() || matches!(b[i], b'.' | b'e' | b'E' | b'-' | b'+')) {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

fn identifiers(text: &str) -> Vec<&str> {
    text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .filter(|w| w.chars().next().is_some_and(|c| c.is_ascii_alphabetic()))
        .collect()
}

fn mutate(text: &str, rng: &mut Lcg) -> String {
    let mut out = text.to_string();
    for _ in 0..1 + rng.below(3) {
        if out.is_empty() {
            break;
        }
        match rng.below(6) {
            0 | 1 => {
                let spans = numbers(&out);
                if let Some(&(s, e)) = spans.get(rng.below(spans.len())) {
                    out.replace_range(s..e, REPLACEMENTS[rng.below(REPLACEMENTS.len())]);
                }
            }
            2 => {
                let lines: Vec<&str> = out.lines().collect();
                let k = rng.below(lines.len());
                out = lines.iter().enumerate().filter(|(i, _)| *i != k).map(|(_, l)| *l).collect::<Vec<_>>().join("\n");
            }
            3 => {
                let lines: Vec<&str> = out.lines().collect();
                let k = rng.below(lines.len());
                let mut copy: Vec<&str> = lines.clone();
                copy.insert(k, lines[k]);
                out = copy.join("\n");
            }
            4 => {
                let words: Vec<String> = identifiers(&out).into_iter().map(str::to_string).collect();
                if words.len() > 2 {
                    let (a, b) = (&words[rng.below(words.len())], &words[rng.below(words.len())]);
                    out = out.replacen(a.as_str(), b, 1);
                }
            }
            _ => {
                let mut cut = rng.below(out.len());
                while !out.is_char_boundary(cut) {
                    cut -= 1;
                }
                out.truncate(cut);
            }
        }
    }
    out
}

#[test]
fn ten_thousand_mutated_scenes_never_panic_and_every_rejection_says_where() {
    fuzz(10_000, 2026);
}

/// The long run, outside the test suite's budget:
/// `cargo test --release -p silt-scene --test fuzz -- --ignored` (a million cases, a few minutes;
/// `SILT_FUZZ_CASES` and `SILT_FUZZ_SEED` change the count and the seed).
#[test]
#[ignore]
fn a_million_mutated_scenes_never_panic() {
    let cases = std::env::var("SILT_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(1_000_000);
    let seed = std::env::var("SILT_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(7);
    fuzz(cases, seed);
}

fn fuzz(cases: usize, seed: u64) {
    let mut sources = Vec::new();
    for entry in std::fs::read_dir(root().join("cases")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "ron") {
            sources.push(std::fs::read_to_string(&path).unwrap());
        }
    }
    let mut rng = Lcg(seed);
    let (mut rejected, mut accepted, mut built) = (0, 0, 0);
    for case in 0..cases {
        let text = mutate(&sources[case % sources.len()], &mut rng);
        let outcome = std::panic::catch_unwind(|| {
            let scene = parse(&text, Path::new("mutated.ron"))?;
            // Build a few of the accepted ones, coarsely: sampling and setup must not panic either.
            if case % 50 == 0 {
                let coarse = scene.with_particle_spacing(scene.particle_spacing * 4.0);
                if let Err(e) = coarse.build() {
                    return Err(silt_scene::SceneError {
                        file: "mutated.ron".into(),
                        line: None,
                        column: None,
                        field: Some(e.field),
                        message: e.message,
                    });
                }
                return Ok(true);
            }
            Ok(false)
        });
        match outcome {
            Err(_) => panic!("the loader panicked on case {case}:\n{text}"),
            Ok(Ok(was_built)) => {
                accepted += 1;
                built += usize::from(was_built);
            }
            Ok(Err(e)) => {
                rejected += 1;
                assert!(
                    e.line.is_some() || e.field.as_deref().is_some_and(|f| !f.is_empty()),
                    "case {case}: a rejection without a line or a field: {e}\n{text}"
                );
                assert!(!e.message.trim().is_empty(), "case {case}: an empty message");
            }
        }
    }
    eprintln!("{rejected} rejected, {accepted} accepted, {built} built");
    // The mutations must actually exercise both paths.
    assert!(rejected > cases * 3 / 10 && accepted > cases / 20, "{rejected} rejected, {accepted} accepted");
    assert!(built > 10, "{built} built");
}
