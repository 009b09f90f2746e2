//! The playback clock: a time in seconds driven by wall-clock ticks, independent of how often the
//! display refreshes, with its own frame rate for stepping and snapping.

/// Slowest and fastest playback speed.
pub const SPEED_RANGE: (f64, f64) = (0.25, 4.0);

/// Playback state: current time, play/pause, loop, speed.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaybackClock {
    time: f64,
    duration: f64,
    fps: f64,
    playing: bool,
    looping: bool,
    speed: f64,
    /// The wall-clock instant of the last tick while playing; `None` right after play starts.
    last_tick: Option<f64>,
}

impl PlaybackClock {
    /// A paused clock at 0 s over `duration` seconds, stepping at `fps` frames per second.
    pub fn new(duration: f64, fps: f64) -> Self {
        PlaybackClock {
            time: 0.0,
            duration: sanitize(duration, 0.0),
            fps: sanitize(fps, 0.0),
            playing: false,
            looping: true,
            speed: 1.0,
            last_tick: None,
        }
    }

    /// Current time in seconds, in `0..=duration`.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Length of the timeline in seconds.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Frames per second used for stepping, snapping and the frame counter.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Whether the clock is running.
    pub fn is_playing(&self) -> bool {
        self.playing
    }

    /// Whether playback wraps to the start at the end (otherwise it stops there).
    pub fn is_looping(&self) -> bool {
        self.looping
    }

    /// Playback speed factor.
    pub fn speed(&self) -> f64 {
        self.speed
    }

    /// Number of frames on the timeline (at least 1).
    pub fn num_frames(&self) -> usize {
        ((self.duration * self.fps + 1e-6).floor() as usize).max(1)
    }

    /// The frame shown at the current time: the last frame that started at or before it.
    pub fn frame(&self) -> usize {
        frame_at(self.time, self.fps, self.num_frames())
    }

    /// Start playing; at the end of a non-looping timeline this restarts from 0.
    pub fn play(&mut self) {
        if !self.looping && self.time >= self.last_frame_time() {
            self.time = 0.0;
        }
        self.playing = true;
        self.last_tick = None;
    }

    /// Stop at the current time.
    pub fn pause(&mut self) {
        self.playing = false;
        self.last_tick = None;
    }

    /// Play if paused, pause if playing.
    pub fn toggle(&mut self) {
        if self.playing {
            self.pause()
        } else {
            self.play()
        }
    }

    /// Turn looping on or off.
    pub fn set_looping(&mut self, looping: bool) {
        self.looping = looping;
    }

    /// Set the speed factor, clamped to [`SPEED_RANGE`].
    pub fn set_speed(&mut self, speed: f64) {
        self.speed = sanitize(speed, 1.0).clamp(SPEED_RANGE.0, SPEED_RANGE.1);
    }

    /// Change the timeline (files reloaded or added), keeping the current time where it still fits.
    pub fn set_timeline(&mut self, duration: f64, fps: f64) {
        self.duration = sanitize(duration, 0.0);
        self.fps = sanitize(fps, 0.0);
        self.time = self.time.clamp(0.0, self.duration);
    }

    /// Advance by wall-clock time: `now` is a monotonic time in seconds (the UI's input time).
    /// The first tick after `play` only records `now`, so a long pause is never played through.
    pub fn tick(&mut self, now: f64) {
        if !self.playing {
            return;
        }
        let Some(last) = self.last_tick.replace(now) else {
            return;
        };
        let dt = (now - last).max(0.0) * self.speed;
        let end = self.last_frame_time();
        if end <= 0.0 {
            return;
        }
        let t = self.time + dt;
        if t <= end {
            self.time = t;
        } else if self.looping {
            // Wrap over the length of the loop: the last frame is shown for one frame time.
            let period = end + self.frame_time();
            self.time = t.rem_euclid(period).min(end);
        } else {
            self.time = end;
            self.pause();
        }
    }

    /// Jump to `t` seconds, snapped to the start of the nearest frame (scrubbing).
    pub fn seek(&mut self, t: f64) {
        let t = sanitize(t, 0.0).clamp(0.0, self.duration);
        self.time = if self.fps > 0.0 {
            let frame = (t * self.fps).round().min((self.num_frames() - 1) as f64);
            frame / self.fps
        } else {
            t
        };
        self.last_tick = None;
    }

    /// Go to frame `frame` (clamped to the timeline).
    pub fn set_frame(&mut self, frame: usize) {
        let frame = frame.min(self.num_frames() - 1);
        self.time = if self.fps > 0.0 {
            frame as f64 / self.fps
        } else {
            0.0
        };
        self.last_tick = None;
    }

    /// Step `delta` frames forward or back from the current frame, pausing playback.
    pub fn step(&mut self, delta: i64) {
        self.pause();
        let frame = (self.frame() as i64 + delta).clamp(0, self.num_frames() as i64 - 1);
        self.set_frame(frame as usize);
    }

    fn frame_time(&self) -> f64 {
        if self.fps > 0.0 { 1.0 / self.fps } else { 0.0 }
    }

    /// Start time of the last frame: where playback ends.
    fn last_frame_time(&self) -> f64 {
        (self.num_frames() - 1) as f64 * self.frame_time()
    }
}

/// The frame of a motion at `fps` shown at time `t`: the last one that started at or before `t`
/// (with a tolerance for times that are a frame start up to rounding), clamped to `num_frames`.
pub fn frame_at(t: f64, fps: f64, num_frames: usize) -> usize {
    if num_frames == 0 || fps.is_nan() || fps <= 0.0 || t.is_nan() || t <= 0.0 {
        return 0;
    }
    ((t * fps + 1e-6).floor() as usize).min(num_frames - 1)
}

fn sanitize(x: f64, fallback: f64) -> f64 {
    if x.is_finite() && x >= 0.0 {
        x
    } else {
        fallback
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 10 frames at 20 fps: frames start at 0, 0.05, …, 0.45 s; the timeline is 0.5 s.
    fn clock() -> PlaybackClock {
        PlaybackClock::new(0.5, 20.0)
    }

    #[test]
    fn first_tick_after_play_does_not_jump() {
        let mut c = clock();
        c.play();
        c.tick(1000.0);
        assert_eq!(c.time(), 0.0);
        c.tick(1000.1);
        assert!((c.time() - 0.1).abs() < 1e-9);
        assert_eq!(c.frame(), 2);
    }

    #[test]
    fn playback_rate_does_not_depend_on_tick_rate() {
        let mut slow = clock();
        let mut fast = clock();
        slow.play();
        fast.play();
        for i in 0..=4 {
            slow.tick(i as f64 * 0.05); // 20 Hz display
        }
        for i in 0..=24 {
            fast.tick(i as f64 * (0.2 / 24.0)); // 120 Hz display
        }
        assert!((slow.time() - 0.2).abs() < 1e-9 && (fast.time() - 0.2).abs() < 1e-9);
        assert_eq!(slow.frame(), 4);
        assert_eq!(fast.frame(), 4);
    }

    #[test]
    fn speed_scales_time_and_is_clamped() {
        let mut c = PlaybackClock::new(10.0, 20.0);
        c.set_speed(2.0);
        c.play();
        c.tick(0.0);
        c.tick(1.0);
        assert!((c.time() - 2.0).abs() < 1e-9);
        c.set_speed(100.0);
        assert_eq!(c.speed(), 4.0);
        c.set_speed(0.01);
        assert_eq!(c.speed(), 0.25);
        c.set_speed(f64::NAN);
        assert_eq!(c.speed(), 1.0);
    }

    #[test]
    fn looping_wraps_and_non_looping_stops_on_the_last_frame() {
        let mut c = clock();
        c.play();
        c.tick(0.0);
        c.tick(0.55); // loop period is 0.5 s (10 frames × 0.05 s)
        assert!((c.time() - 0.05).abs() < 1e-9, "{}", c.time());
        assert!(c.is_playing());

        let mut c = clock();
        c.set_looping(false);
        c.play();
        c.tick(0.0);
        c.tick(3.0);
        assert!((c.time() - 0.45).abs() < 1e-9);
        assert_eq!(c.frame(), 9);
        assert!(!c.is_playing());
        c.play(); // replays from the start
        assert_eq!(c.time(), 0.0);
    }

    #[test]
    fn pause_freezes_time_and_resume_does_not_skip_the_pause() {
        let mut c = PlaybackClock::new(10.0, 20.0);
        c.play();
        c.tick(0.0);
        c.tick(0.5);
        c.pause();
        c.tick(5.0);
        assert!((c.time() - 0.5).abs() < 1e-9);
        c.play();
        c.tick(9.0);
        c.tick(9.25);
        assert!((c.time() - 0.75).abs() < 1e-9);
    }

    #[test]
    fn seek_snaps_to_the_nearest_frame_and_clamps() {
        let mut c = clock();
        c.seek(0.124);
        assert!((c.time() - 0.10).abs() < 1e-12);
        c.seek(0.126);
        assert!((c.time() - 0.15).abs() < 1e-12);
        c.seek(99.0);
        assert_eq!(c.frame(), 9);
        assert!((c.time() - 0.45).abs() < 1e-12);
        c.seek(-1.0);
        assert_eq!(c.time(), 0.0);
    }

    #[test]
    fn step_moves_by_frames_pauses_and_stays_in_range() {
        let mut c = clock();
        c.play();
        c.step(3);
        assert!(!c.is_playing());
        assert_eq!(c.frame(), 3);
        c.step(-1);
        assert_eq!(c.frame(), 2);
        c.step(-10);
        assert_eq!(c.frame(), 0);
        c.step(100);
        assert_eq!(c.frame(), 9);
    }

    #[test]
    fn frame_at_maps_times_of_other_frame_rates() {
        // A 120 fps motion next to a 20 fps timeline: at 0.1 s it shows its frame 12.
        assert_eq!(frame_at(0.1, 120.0, 1000), 12);
        assert_eq!(frame_at(0.1, 20.0, 10), 2);
        assert_eq!(frame_at(5.0, 20.0, 10), 9);
        assert_eq!(frame_at(-1.0, 20.0, 10), 0);
        assert_eq!(frame_at(1.0, 20.0, 0), 0);
        // 3 × (1/30) s in floating point is just below 0.1; it is still frame 3.
        assert_eq!(frame_at(3.0 * (1.0 / 30.0), 30.0, 100), 3);
    }

    #[test]
    fn set_timeline_keeps_the_time_when_it_still_fits() {
        let mut c = PlaybackClock::new(10.0, 20.0);
        c.seek(4.0);
        c.set_timeline(8.0, 20.0);
        assert!((c.time() - 4.0).abs() < 1e-12);
        c.set_timeline(2.0, 20.0);
        assert_eq!(c.time(), 2.0);
    }
}
