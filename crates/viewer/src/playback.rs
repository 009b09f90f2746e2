//! Sound for `--audio`: when to start, seek and pause the sound so that it follows the playback
//! clock ([`SoundSync`], tested without a device), and a rodio player that does it
//! ([`AudioPlayer`], feature `audio`). Without an output device the viewer stays silent and says
//! so; it never fails because of sound.

use crate::clock::PlaybackClock;

/// A clock step larger than this (seconds of source time) between two frames is a jump (scrub,
/// loop) and re-seeks the sound.
const MAX_STEP: f64 = 0.25;

/// What the sound should do after a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SoundAction {
    /// Keep going as it is (playing along, or silent).
    Keep,
    /// Stop: the clock paused or ran past the end of the audio.
    Pause,
    /// (Re)start at `at` seconds of the recording, at `speed`.
    Start {
        /// Position in the recording, seconds.
        at: f64,
        /// Playback speed factor.
        speed: f64,
    },
}

/// Follows the clock and says when the sound must be started, moved or stopped. Between jumps
/// the sound runs on its own clock (rodio's position counts output time, not source time, once the
/// speed changes, so it is not compared with the playback clock).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SoundSync {
    /// Clock time and speed at the last frame while sounding; `None` while silent.
    last: Option<(f64, f64)>,
}

impl SoundSync {
    /// The action for this frame, given the clock and the length of the recording.
    pub fn update(&mut self, clock: &PlaybackClock, audio_duration: f64) -> SoundAction {
        let (t, speed) = (clock.time(), clock.speed());
        if !clock.is_playing() || t >= audio_duration {
            return if self.last.take().is_some() {
                SoundAction::Pause
            } else {
                SoundAction::Keep
            };
        }
        let jumped = match self.last {
            None => true,
            Some((last_t, last_speed)) => {
                t < last_t || t - last_t > MAX_STEP * speed || last_speed != speed
            }
        };
        self.last = Some((t, speed));
        if jumped {
            SoundAction::Start { at: t, speed }
        } else {
            SoundAction::Keep
        }
    }
}

/// An open output device playing one track.
#[cfg(feature = "audio")]
pub struct AudioPlayer {
    _sink: rodio::MixerDeviceSink,
    player: rodio::Player,
    buffer: rodio::buffer::SamplesBuffer,
    duration: f64,
    sync: SoundSync,
}

#[cfg(feature = "audio")]
impl std::fmt::Debug for AudioPlayer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AudioPlayer")
            .field("duration", &self.duration)
            .finish_non_exhaustive()
    }
}

#[cfg(feature = "audio")]
impl AudioPlayer {
    /// Open the default output device for `track`; the error text says why there is no sound.
    pub fn open(track: &crate::AudioTrack) -> Result<AudioPlayer, String> {
        use std::num::NonZero;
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
            sync: SoundSync::default(),
        })
    }

    /// Follow the clock: play, pause, speed and position.
    pub fn sync(&mut self, clock: &PlaybackClock) {
        match self.sync.update(clock, self.duration) {
            SoundAction::Keep => {}
            SoundAction::Pause => self.player.pause(),
            SoundAction::Start { at, speed } => {
                if self.player.empty() {
                    self.player.append(self.buffer.clone());
                }
                self.player.set_speed(speed as f32);
                // A failed seek leaves the sound where it was; the next jump tries again.
                let _ = self.player.try_seek(std::time::Duration::from_secs_f64(at));
                self.player.play();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn playing_clock() -> PlaybackClock {
        let mut c = PlaybackClock::new(10.0, 20.0);
        c.play();
        c.tick(0.0);
        c
    }

    #[test]
    fn sound_starts_with_the_clock_and_then_runs_on_its_own() {
        let mut sync = SoundSync::default();
        let mut c = PlaybackClock::new(10.0, 20.0);
        assert_eq!(
            sync.update(&c, 5.0),
            SoundAction::Keep,
            "paused from the start: nothing to stop"
        );
        c.seek(1.0);
        c.play();
        c.tick(100.0);
        assert_eq!(
            sync.update(&c, 5.0),
            SoundAction::Start {
                at: 1.0,
                speed: 1.0
            }
        );
        for k in 1..=10 {
            c.tick(100.0 + k as f64 / 60.0);
            assert_eq!(sync.update(&c, 5.0), SoundAction::Keep);
        }
        c.pause();
        assert_eq!(sync.update(&c, 5.0), SoundAction::Pause);
        assert_eq!(sync.update(&c, 5.0), SoundAction::Keep);
    }

    #[test]
    fn scrubbing_looping_and_speed_changes_reseek() {
        let mut sync = SoundSync::default();
        let mut c = playing_clock();
        assert!(matches!(sync.update(&c, 20.0), SoundAction::Start { .. }));
        c.seek(4.0); // scrub forward
        assert_eq!(
            sync.update(&c, 20.0),
            SoundAction::Start {
                at: 4.0,
                speed: 1.0
            }
        );
        c.seek(2.0); // and back
        assert_eq!(
            sync.update(&c, 20.0),
            SoundAction::Start {
                at: 2.0,
                speed: 1.0
            }
        );
        c.set_speed(2.0);
        assert_eq!(
            sync.update(&c, 20.0),
            SoundAction::Start {
                at: 2.0,
                speed: 2.0
            }
        );
        // At 2× a 60 Hz frame advances 1/30 s of source time: not a jump.
        c.tick(1.0 / 60.0);
        assert_eq!(sync.update(&c, 20.0), SoundAction::Keep);
    }

    #[test]
    fn sound_stops_past_the_end_of_the_recording() {
        let mut sync = SoundSync::default();
        let mut c = playing_clock();
        assert!(matches!(sync.update(&c, 0.5), SoundAction::Start { .. }));
        c.tick(0.6);
        assert!(c.is_playing());
        assert_eq!(sync.update(&c, 0.5), SoundAction::Pause);
    }
}
