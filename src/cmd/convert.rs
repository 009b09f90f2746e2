//! `gesturegen convert`: turn an original FineMotion checkpoint and its `mean_pose.npz` into one
//! self-contained model bundle (`.safetensors` with weights, normalisation and metadata).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use output::{Overwrite, check_writable, write_bytes_atomic};

/// Model kinds on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KindArg {
    /// ContextSeq2Seq (audio context + per-frame words; master branch).
    Context,
    /// Audio-only Seq2Seq on centre frames (seq2seq branch).
    Seq2seq,
    /// Audio-only Seq2Seq trained with --with_context.
    Seq2seqContext,
    /// WordsSeq2Seq without context.
    Words,
    /// WordsSeq2Seq with --with_context (the README's recipe).
    WordsContext,
}

impl From<KindArg> for model::ModelKind {
    fn from(k: KindArg) -> Self {
        match k {
            KindArg::Context => model::ModelKind::Context,
            KindArg::Seq2seq => model::ModelKind::Seq2Seq,
            KindArg::Seq2seqContext => model::ModelKind::Seq2SeqContext,
            KindArg::Words => model::ModelKind::Words,
            KindArg::WordsContext => model::ModelKind::WordsContext,
        }
    }
}

/// Arguments of `convert`.
#[derive(Debug, Args)]
pub struct ConvertArgs {
    /// The original weights: a PyTorch-Lightning `.ckpt` (torch >= 1.6 zip format), a `.pth`
    /// state dict, or a `.safetensors` file with the original state_dict names.
    #[arg(long, value_name = "X.ckpt|X.safetensors")]
    pub checkpoint: PathBuf,
    /// The `mean_pose.npz` (`max_val`, `mean_pose`) the model was trained with.
    #[arg(long, value_name = "mean_pose.npz")]
    pub mean_pose: PathBuf,
    /// Model kind; inferred from the tensor names when absent.
    #[arg(long, value_enum)]
    pub kind: Option<KindArg>,
    /// GloVe text file the text models were trained with (its word list is stored in the bundle).
    #[arg(long, value_name = "G.txt")]
    pub glove: Option<PathBuf>,
    /// Sample rate of the training audio in Hz, recorded in the bundle.
    #[arg(long, value_name = "HZ")]
    pub sample_rate: Option<u32>,
    /// BVH file whose skeleton the model's output drives, stored as the bundle's template.
    #[arg(long, value_name = "T.bvh")]
    pub skeleton: Option<PathBuf>,
    /// Output bundle.
    #[arg(short, long, value_name = "bundle.safetensors")]
    pub output: PathBuf,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

/// Convert a checkpoint into a model bundle.
pub fn run(args: ConvertArgs) -> Result<()> {
    let overwrite = Overwrite::from_force(args.force);
    check_writable(&args.output, overwrite)?;
    let vocabulary = match &args.glove {
        Some(g) => Some(text::read_glove(g, false)?.tokens),
        None => None,
    };
    let skeleton_template = match &args.skeleton {
        Some(p) => Some(
            std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?,
        ),
        None => None,
    };
    let bundle = model::ModelBundle::convert(model::ConvertOptions {
        checkpoint: &args.checkpoint,
        mean_pose: &args.mean_pose,
        kind: args.kind.map(Into::into),
        vocabulary,
        training_sample_rate: args.sample_rate,
        skeleton_template,
        converted_by: format!("gesturegen {}", env!("CARGO_PKG_VERSION")),
    })?;
    write_bytes_atomic(&args.output, overwrite, &bundle.to_bytes()?)?;
    let hp = &bundle.info.hparams;
    let params: usize = bundle
        .weights
        .tensors
        .values()
        .map(|t| t.elem_count())
        .sum();
    eprintln!(
        "{}: {} model, {} tensors ({params} values){}{}",
        args.output.display(),
        hp.kind,
        bundle.weights.tensors.len(),
        bundle
            .vocabulary
            .as_ref()
            .map(|v| format!(", vocabulary of {} words", v.len()))
            .unwrap_or_default(),
        bundle
            .info
            .provenance
            .notes
            .iter()
            .map(|n| format!("; {n}"))
            .collect::<String>()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use super::*;

    fn fixture(case: &str, file: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("crates/model/tests/fixtures/parity")
            .join(case)
            .join(file)
    }

    fn args(case: &str, glove: bool, output: &Path) -> ConvertArgs {
        ConvertArgs {
            checkpoint: fixture(case, "checkpoint.ckpt"),
            mean_pose: fixture(case, "mean_pose.npz"),
            kind: None,
            glove: glove.then(|| fixture("context_seq2seq", "glove_tiny.txt")),
            sample_rate: Some(8000),
            skeleton: None,
            output: output.to_path_buf(),
            force: false,
        }
    }

    #[test]
    fn convert_writes_a_bundle_that_loads_and_refuses_to_overwrite() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("context.safetensors");
        run(args("context_seq2seq", true, &out)).unwrap();
        let bundle = model::ModelBundle::load(&out).unwrap();
        assert_eq!(bundle.info.hparams.kind, model::ModelKind::Context);
        assert_eq!(bundle.info.training_sample_rate, Some(8000));
        assert_eq!(bundle.vocabulary.as_ref().map(Vec::len), Some(62));
        let err = run(args("context_seq2seq", true, &out)).unwrap_err();
        assert!(
            err.to_string()
                .contains("already exists (pass --force to overwrite)"),
            "{err}"
        );
        let mut forced = args("seq2seq_audio", false, &out);
        forced.force = true;
        run(forced).unwrap();
        assert_eq!(
            model::ModelBundle::load(&out).unwrap().info.hparams.kind,
            model::ModelKind::Seq2Seq
        );
    }

    #[test]
    fn a_text_model_without_glove_is_an_error_and_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("words.safetensors");
        let err = crate::cli::one_line(&run(args("words_seq2seq", false, &out)).unwrap_err());
        assert!(
            err.contains("a words-context model needs its vocabulary") && err.contains("--glove"),
            "{err}"
        );
        assert!(!out.exists());
    }
}
