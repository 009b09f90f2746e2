//! The parser never panics: random bytes and mutations of valid files either parse or give an error;
//! whatever parses also writes and re-parses to the same value.

use bvh::Bvh;
use proptest::prelude::*;

const SMALL: &str = "HIERARCHY\nROOT Hips\n{\n\tOFFSET 1 2 3\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
                     \tJOINT Spine\n\t{\n\t\tOFFSET 0 10 0\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 5 0\n\t\t}\n\t}\n}\n\
                     MOTION\nFrames: 2\nFrame Time: 0.0166667\n1 2 3 4 5 6 7 8 9\n-1e-3 0 0 0 0 0 0 0 1.5\n";

fn check(bytes: &[u8]) {
    if let Ok(b) = Bvh::from_bytes(bytes) {
        let again = Bvh::from_str(&b.to_string()).expect("written output re-parses");
        assert_eq!(again, b);
        let _ = b.world_positions();
    }
}

#[derive(Debug, Clone)]
enum Edit {
    Delete(usize, usize),
    Insert(usize, Vec<u8>),
    Replace(usize, u8),
}

fn edit() -> impl Strategy<Value = Edit> {
    let tokens = prop::sample::select(vec![
        b"{".to_vec(),
        b"}".to_vec(),
        b"\n".to_vec(),
        b" ".to_vec(),
        b"JOINT X\n{\nOFFSET 0 0 0\n".to_vec(),
        b"End Site\n".to_vec(),
        b"nan".to_vec(),
        b"1e999".to_vec(),
        b"-".to_vec(),
        b"ROOT".to_vec(),
        b"MOTION".to_vec(),
        b"CHANNELS 9".to_vec(),
        b"Frames: 99999999999999999999".to_vec(),
        b"\xff\xfe".to_vec(),
    ]);
    prop_oneof![
        (any::<usize>(), 1usize..20).prop_map(|(p, n)| Edit::Delete(p, n)),
        (any::<usize>(), tokens).prop_map(|(p, t)| Edit::Insert(p, t)),
        (any::<usize>(), any::<u8>()).prop_map(|(p, c)| Edit::Replace(p, c)),
    ]
}

fn apply(mut text: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for e in edits {
        let len = text.len().max(1);
        match e {
            Edit::Delete(p, n) => {
                let p = p % len;
                let end = (p + n).min(text.len());
                if p < end {
                    text.drain(p..end);
                }
            }
            Edit::Insert(p, t) => {
                let p = p % (text.len() + 1);
                text.splice(p..p, t.iter().copied());
            }
            Edit::Replace(p, c) => {
                if !text.is_empty() {
                    let p = p % text.len();
                    text[p] = *c;
                }
            }
        }
    }
    text
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        check(&bytes);
    }

    #[test]
    fn random_bytes_after_a_valid_header_never_panic(tail in prop::collection::vec(any::<u8>(), 0..200)) {
        let mut bytes = SMALL.as_bytes()[..SMALL.find("MOTION").unwrap()].to_vec();
        bytes.extend(tail);
        check(&bytes);
    }

    #[test]
    fn mutated_valid_files_never_panic(edits in prop::collection::vec(edit(), 1..6)) {
        check(&apply(SMALL.as_bytes().to_vec(), &edits));
    }
}

#[test]
fn the_unmutated_seed_file_is_valid() {
    assert_eq!(Bvh::from_str(SMALL).unwrap().num_frames(), 2);
}

#[test]
fn hostile_nesting_and_huge_counts_give_errors_not_crashes() {
    let deep = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\n".to_string()
        + &"JOINT b\n{\nOFFSET 0 0 0\n".repeat(100_000);
    let e = Bvh::from_str(&deep).unwrap_err().to_string();
    assert!(e.contains("nested deeper than 256"), "{e}");
    let huge = SMALL.replace("Frames: 2", "Frames: 18446744073709551615");
    let e = Bvh::from_str(&huge).unwrap_err().to_string();
    assert!(
        e.contains("declares 18446744073709551615 frames, but only 2 motion lines were found"),
        "{e}"
    );
}
