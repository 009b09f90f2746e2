//! The microphone for `gesturegen live` (feature `sound`: cpal on ALSA, which needs the ALSA
//! headers to build): the default input device or one named, delivering blocks of interleaved
//! float samples to [`crate::live::Input::Blocks`].

use anyhow::{Context, Result, bail};
use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};

/// What to do instead, for every error of this module.
const INSTEAD: &str =
    "play a file with --input FILE.wav, or pipe raw PCM with --stdin s16le:RATE:CHANNELS";

/// The names of the input devices.
pub fn list_devices() -> Result<Vec<String>> {
    let host = cpal::default_host();
    let devices = host
        .input_devices()
        .with_context(|| format!("cannot list the audio input devices; {INSTEAD}"))?;
    Ok(devices.map(|d| d.to_string()).collect())
}

/// A running microphone: the blocks arrive on `source.blocks` while `stream` is kept.
pub struct Microphone {
    /// Keeps the device recording; dropping it stops the input.
    pub stream: cpal::Stream,
    /// The blocks, for the live chain.
    pub source: crate::live::Arriving,
}

/// Open `device` (by name) or the default input device, in its default configuration.
pub fn open(device: Option<&str>) -> Result<Microphone> {
    let host = cpal::default_host();
    let dev = match device {
        None => host.default_input_device().with_context(|| {
            format!("no microphone: this machine has no audio input device; {INSTEAD}")
        })?,
        Some(name) => {
            let devices = host
                .input_devices()
                .with_context(|| format!("cannot list the audio input devices; {INSTEAD}"))?;
            let mut found = None;
            let mut names = Vec::new();
            for d in devices {
                let n = d.to_string();
                if n == name {
                    found = Some(d);
                    break;
                }
                names.push(n);
            }
            match found {
                Some(d) => d,
                None => bail!(
                    "--device {name:?}: no such input device (there are: {}); {INSTEAD}",
                    if names.is_empty() {
                        "none".to_owned()
                    } else {
                        names.join(", ")
                    }
                ),
            }
        }
    };
    let label = dev.to_string();
    let config = dev.default_input_config().with_context(|| {
        format!("microphone {label:?}: no usable input configuration; {INSTEAD}")
    })?;
    let (rate, channels) = (config.sample_rate(), config.channels());
    let (tx, rx) = std::sync::mpsc::channel::<Vec<f32>>();
    let on_error = |e: cpal::Error| eprintln!("warning: microphone: {e}");
    let stream = match config.sample_format() {
        cpal::SampleFormat::F32 => dev.build_input_stream(
            config.config(),
            move |data: &[f32], _: &cpal::InputCallbackInfo| {
                let _ = tx.send(data.to_vec());
            },
            on_error,
            None,
        ),
        cpal::SampleFormat::I16 => dev.build_input_stream(
            config.config(),
            move |data: &[i16], _: &cpal::InputCallbackInfo| {
                let _ = tx.send(data.iter().map(|&v| f32::from(v) / 32768.0).collect());
            },
            on_error,
            None,
        ),
        other => bail!("microphone {label:?}: its sample format {other:?} is not read; {INSTEAD}"),
    }
    .with_context(|| format!("microphone {label:?}: cannot open it; {INSTEAD}"))?;
    stream
        .play()
        .with_context(|| format!("microphone {label:?}: cannot start it; {INSTEAD}"))?;
    Ok(Microphone {
        stream,
        source: crate::live::Arriving {
            name: format!("microphone {label}"),
            rate,
            channels,
            blocks: rx,
        },
    })
}
