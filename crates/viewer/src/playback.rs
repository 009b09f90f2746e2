//! Sound for `--audio`: a rodio player slaved to the playback clock. Without an output device
//! the viewer stays silent and says so; it never fails because of sound.

use std::num::NonZero;
use std::time::Duration;

use crate::clock::PlaybackClock;
use crate::waveform::AudioTrack;

/// A clock step larger than this between two frames is a jump (scrub, loop) and re-seeks the sound.
const MAX_STEP: f64 = 0.25;

/// An open output device playing one track.
pub struct AudioPlayer {
    _sink: rodio::MixerDeviceSink,
    player: rodio::Player,
    buffer: rodio::buffer::SamplesBuffer,
    duration: f64,
    /// Clock time and speed at the last sync while playing; `None` while silent.
    last: Option<(f64, f64)>,
}

impl std::fmt::Debug for AudioPlayer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AudioPlayer")
            .field("duration", &self.duration)
            .finish_non_exhaustive()
    }
}

impl AudioPlayer {
    /// Open the default output device for `track`; the error text says why there is no sound.
    pub fn open(track: &AudioTrack) -> Result<AudioPlayer, String> {
        let channels = NonZero::new(track.channels).ok_or("the WAV has no channels")?;
        let rate = NonZero::new(track.sample_rate).ok_or("the WAV has a zero sample rate")?;
        let mut sink = rodio::DeviceSinkBuilder::open_default_sink().map_err(|e| e.to_string())?;
        sink.log_on_drop(false);
        let player = rodio::Player::connect_new(sink.mixer());
        player.pause();
        let samples: Vec<rodio::Sample> =
            track.samples.iter().map(|&s| s as rodio::Sample).collect();
        let buffer = rodio::buffer::SamplesBuffer::new(channels, rate, samples);
        player.append(buffer.clone());
        Ok(AudioPlayer {
            _sink: sink,
            player,
            buffer,
            duration: track.duration(),
            last: None,
        })
    }

    /// Follow the clock: play, pause, speed and position. The sound runs on its own between
    /// jumps of the clock (rodio's position counts output time, not source time, once the speed
    /// changes, so it is not compared with the clock).
    pub fn sync(&mut self, clock: &PlaybackClock) {
        let t = clock.time();
        let speed = clock.speed();
        if !clock.is_playing() || t >= self.duration {
            if !self.player.is_paused() {
                self.player.pause();
            }
            self.last = None;
            return;
        }
        let jumped = match self.last {
            None => true,
            Some((last_t, last_speed)) => {
                t < last_t || t - last_t > MAX_STEP * speed || last_speed != speed
            }
        };
        self.last = Some((t, speed));
        if !jumped {
            return;
        }
        if self.player.empty() {
            self.player.append(self.buffer.clone());
        }
        self.player.set_speed(speed as f32);
        // A failed seek leaves the sound where it was; the next jump tries again.
        let _ = self.player.try_seek(Duration::from_secs_f64(t));
        self.player.play();
    }
}
