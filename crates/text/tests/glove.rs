//! GloVe text reading: tokens, vectors, Python-compatible line and field splitting, errors.

use text::{VocabKind, parse_glove, read_glove};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");

#[test]
fn glove_tiny_reads_with_and_without_vectors() {
    let path = format!("{FIXTURES}/glove_tiny.txt");
    let full = read_glove(&path, true).unwrap();
    assert_eq!(full.tokens.len(), 62);
    assert_eq!(&full.tokens[..3], ["the", ",", "."]);
    assert_eq!(full.dim, 100);
    assert_eq!(full.vectors.len(), 62 * 100);
    // first values of the first line: "the 0.372929 -0.053937 -0.439108 …"
    assert_eq!(&full.vectors[..3], [0.372929f32, -0.053937, -0.439108]);
    let tokens_only = read_glove(&path, false).unwrap();
    assert_eq!(tokens_only.tokens, full.tokens);
    assert_eq!(tokens_only.dim, 100);
    assert!(tokens_only.vectors.is_empty());
    assert_eq!(tokens_only.embedding_init(VocabKind::Words), None);
}

#[test]
fn context_embedding_init_has_zero_pad_and_ones_unk_rows_first() {
    let glove = read_glove(format!("{FIXTURES}/glove_tiny.txt"), true).unwrap();
    let table = glove.embedding_init(VocabKind::Context).unwrap();
    assert_eq!(table.len(), 64 * 100);
    assert!(table[..100].iter().all(|&v| v == 0.0));
    assert!(table[100..200].iter().all(|&v| v == 1.0));
    assert_eq!(&table[200..], &glove.vectors[..]);
    assert_eq!(
        glove.embedding_init(VocabKind::Words).unwrap(),
        glove.vectors
    );
}

#[test]
fn lines_and_fields_split_as_python_text_mode_does() {
    // \r\n and lone \r end lines; tabs, NBSP and U+001F separate fields (str.split()).
    let text = "a 1 2\r\nb\t3 4\rc\u{a0}5\u{1f}6  \nd 7 8";
    let glove = parse_glove(text.as_bytes(), "mem", true).unwrap();
    assert_eq!(glove.tokens, ["a", "b", "c", "d"]);
    assert_eq!(glove.vectors, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
}

#[test]
fn malformed_lines_are_reported_with_their_number() {
    let msg = parse_glove(&b"a 1 2\n\nb 3 4\n"[..], "g.txt", false)
        .unwrap_err()
        .to_string();
    assert_eq!(
        msg,
        "g.txt, line 2: blank line, expected a token and its vector"
    );
    let msg = parse_glove(&b"a 1 2\nb 3 4\nc 5\n"[..], "g.txt", true)
        .unwrap_err()
        .to_string();
    assert_eq!(
        msg,
        "g.txt, line 3: token \"c\" has 1 values, the first line has 2"
    );
    let msg = parse_glove(&b"a 1 2\nb 3 x4\n"[..], "g.txt", true)
        .unwrap_err()
        .to_string();
    assert_eq!(msg, "g.txt, line 2: \"x4\" is not a number (token \"b\")");
    let msg = parse_glove(&b"a 1\n\xffb 2\n"[..], "g.txt", false)
        .unwrap_err()
        .to_string();
    assert_eq!(msg, "g.txt, line 2: not UTF-8 (byte 0)");
    let msg = read_glove("/nonexistent/glove.txt", false)
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("cannot read /nonexistent/glove.txt: "),
        "{msg}"
    );
}
