//! Nothing panics on any input: thousands of random mutations of the embedded scenes (bytes
//! flipped, lines dropped or duplicated, numbers replaced by extreme values) go through the
//! scene parser and validator, which must return Ok or a list of problems, never panic.

use std::panic;
use std::path::Path;

/// xorshift64*: a tiny deterministic generator, so a failure reproduces.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const EXTREMES: &[&str] = &[
    "0",
    "-1",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "4294967295",
    "4294967296",
    "-9223372036854775808",
    "\"\"",
    "[]",
    "{}",
    "true",
    "[1e308, 1e308, 1e308]",
    "[0, 0, 0]",
];

fn mutate(text: &str, rng: &mut Rng) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for _ in 0..1 + rng.below(3) {
        if lines.is_empty() {
            break;
        }
        let i = rng.below(lines.len());
        match rng.below(4) {
            0 => {
                lines.remove(i);
            }
            1 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            2 => {
                if let Some(eq) = lines[i].find('=') {
                    let v = EXTREMES[rng.below(EXTREMES.len())];
                    lines[i] = format!("{}= {v}", &lines[i][..eq]);
                }
            }
            _ => {
                let mut b = lines[i].clone().into_bytes();
                if !b.is_empty() {
                    let k = rng.below(b.len());
                    b[k] = b"[]{}=\",.#x0-"[rng.below(12)];
                }
                lines[i] = String::from_utf8_lossy(&b).into_owned();
            }
        }
    }
    lines.join("\n")
}

#[test]
fn random_mutations_never_panic() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut invalid = 0;
    let mut total = 0;
    for s in coupler::scene::embedded::all() {
        for _ in 0..400 {
            let text = mutate(s.text, &mut rng);
            let r = panic::catch_unwind(|| {
                coupler::scene::from_text(&text, coupler::scene::SceneOrigin::Text, Path::new(""))
                    .map(|l| coupler::scene::summary::SceneSummary::of(&l).to_string())
            });
            match r {
                Ok(Ok(_)) => {}
                Ok(Err(e)) => {
                    invalid += 1;
                    assert!(!e.to_string().is_empty());
                }
                Err(_) => panic!("panic on input:\n{text}"),
            }
            total += 1;
        }
    }
    println!("{total} mutated scenes, {invalid} refused with problems, none panicked");
    assert!(invalid > total / 4, "the mutations should mostly break the scenes");
}
