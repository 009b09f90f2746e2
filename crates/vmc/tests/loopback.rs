//! A VMC receiver on a loopback UDP port decodes the playout's bundles with the OSC crate and
//! rebuilds the humanoid from them: every bone points where its Trinity bone does.

use std::collections::HashMap;
use std::net::UdpSocket;
use std::time::Duration;

use bvh::features::trinity_template;
use bvh::retarget::{BoneMap, HumanBone};
use bvh::{Bvh, Channel};
use glam::{DQuat, DVec3};
use rosc::{OscPacket, OscType};

/// Trinity frames with every rotation channel random in ±70° and the root moving.
fn random_trinity(frames: usize, seed: u64) -> Bvh {
    let mut g = rng::SplitMix64::new(seed);
    let value = |c: Channel| {
        if c.is_rotation() {
            g.range(-70.0, 70.0)
        } else {
            g.range(-30.0, 30.0)
        }
    };
    trinity_template()
        .with_motion_from(frames, 0.05, value)
        .unwrap()
}

/// One received bundle: time, and per address the argument lists.
struct Received {
    time: f64,
    ok: Vec<i32>,
    root: Vec<OscType>,
    /// bone name → (local position, local rotation), Unity frame
    bones: HashMap<String, (DVec3, DQuat)>,
    messages: usize,
}

fn receive(socket: &UdpSocket) -> Option<Received> {
    let mut buf = [0u8; 65536];
    let n = socket.recv(&mut buf).ok()?;
    let (_, packet) = rosc::decoder::decode_udp(&buf[..n]).expect("a valid OSC packet");
    let OscPacket::Bundle(bundle) = packet else {
        panic!("not a bundle: {packet:?}")
    };
    let mut r = Received {
        time: f64::NAN,
        ok: Vec::new(),
        root: Vec::new(),
        bones: HashMap::new(),
        messages: bundle.content.len(),
    };
    let f = |a: &OscType| match a {
        OscType::Float(v) => f64::from(*v),
        other => panic!("not a float: {other:?}"),
    };
    for p in bundle.content {
        let OscPacket::Message(m) = p else {
            panic!("nested bundle")
        };
        match m.addr.as_str() {
            "/VMC/Ext/OK" => r.ok = m.args.iter().map(|a| a.clone().int().unwrap()).collect(),
            "/VMC/Ext/T" => r.time = f(&m.args[0]),
            "/VMC/Ext/Root/Pos" => r.root = m.args,
            "/VMC/Ext/Bone/Pos" => {
                assert_eq!(m.args.len(), 8, "{m:?}");
                let name = m.args[0].clone().string().unwrap();
                let v: Vec<f64> = m.args[1..].iter().map(f).collect();
                let pos = DVec3::new(v[0], v[1], v[2]);
                let rot = DQuat::from_xyzw(v[3], v[4], v[5], v[6]);
                r.bones.insert(name, (pos, rot));
            }
            other => panic!("unexpected address {other}"),
        }
    }
    Some(r)
}

#[test]
fn a_receiver_rebuilds_every_bone_direction() {
    let receiver = UdpSocket::bind("127.0.0.1:0").unwrap();
    receiver
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let to = receiver.local_addr().unwrap();
    let motion = random_trinity(24, 3);
    let source = vmc::PoseSource::new(&motion).unwrap();
    let options = vmc::PlayoutOptions {
        source_fps: 20.0,
        fps: 20.0,
        speed: 10.0,
        start_delay: Duration::ZERO,
    };
    let playout = vmc::Playout::start(to, source, options, || false).unwrap();
    for f in motion.frames() {
        playout.push(f.to_vec());
    }
    let mut got = Vec::new();
    while got.len() < motion.num_frames() {
        got.push(receive(&receiver).expect("a bundle within 5 s"));
    }
    let stats = playout.finish().unwrap();
    assert_eq!(stats.bundles, motion.num_frames(), "{stats:?}");
    eprintln!(
        "{} bundles, {} messages each, {} bytes each (largest {}), {:.0} messages/s at 10× real time",
        stats.bundles,
        got[0].messages,
        stats.bytes / stats.bundles,
        stats.max_bundle,
        stats.messages_per_second()
    );

    // The receiver's humanoid: rest offsets from the first bundle's bone positions, rotations
    // from each bundle, both turned back from Unity's frame (X mirrored) into BVH's.
    let mirror = |v: DVec3| DVec3::new(-v.x, v.y, v.z);
    let unmirror_q = |q: DQuat| DQuat::from_xyzw(q.x, -q.y, -q.z, q.w);
    let trinity = BoneMap::from_names(&motion).unwrap();
    let positions = motion.world_positions();
    let mut worst = 0.0f64;
    for r in &got {
        assert_eq!(r.ok, vec![1]);
        assert_eq!(r.root[0], OscType::String("root".into()));
        assert_eq!(r.bones.len(), bvh::retarget::NUM_BONES);
        assert_eq!(r.messages, 3 + bvh::retarget::NUM_BONES);
        let frame = (r.time * 20.0).round() as usize;
        assert!(
            (r.time * 20.0 - frame as f64).abs() < 1e-3,
            "time {}",
            r.time
        );
        let mut world: HashMap<HumanBone, (DVec3, DQuat)> = HashMap::new();
        for b in HumanBone::all() {
            let (p, q) = r.bones[b.name()];
            let (p, q) = (mirror(p) * 100.0, unmirror_q(q));
            let w = match b.parent() {
                None => (p, q),
                Some(parent) => {
                    let (pp, pq) = world[&parent];
                    (pp + pq * p, pq * q)
                }
            };
            world.insert(b, w);
        }
        let src = positions.frame(frame);
        for b in HumanBone::all() {
            // bones with a child on the aim chain: Hips→Spine, arm chains, fingers
            let aim = match b.name() {
                "Head" => continue,
                n if n.ends_with("Distal") || n.ends_with("Toes") => continue,
                n if n.ends_with("Hand") => {
                    HumanBone::from_name(&format!("{}MiddleProximal", &n[..n.len() - 4])).unwrap()
                }
                "Hips" => HumanBone::from_name("Spine").unwrap(),
                _ => HumanBone::all().find(|c| c.parent() == Some(b)).unwrap(),
            };
            let here = DVec3::from_array(src[trinity.joint(b).unwrap()]);
            let there = DVec3::from_array(src[trinity.joint(aim).unwrap()]);
            let got_dir = world[&aim].0 - world[&b].0;
            let angle = got_dir.angle_between(there - here).to_degrees();
            assert!(angle < 1.0, "frame {frame} {b}: {angle}°");
            worst = worst.max(angle);
        }
    }
    // f32 on the wire
    assert!(worst < 0.05, "worst {worst}°");
}

#[test]
fn sixty_fps_interpolates_between_the_poses() {
    let receiver = UdpSocket::bind("127.0.0.1:0").unwrap();
    receiver
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let motion = random_trinity(5, 9);
    let source = vmc::PoseSource::new(&motion).unwrap();
    let poses: Vec<_> = motion.frames().map(|f| source.pose(f)).collect();
    let options = vmc::PlayoutOptions {
        source_fps: 20.0,
        fps: 60.0,
        speed: 10.0,
        start_delay: Duration::ZERO,
    };
    let playout =
        vmc::Playout::start(receiver.local_addr().unwrap(), source, options, || false).unwrap();
    for f in motion.frames() {
        playout.push(f.to_vec());
    }
    let stats = playout.finish().unwrap();
    // frames 0, ⅓, ⅔, 1, … 4
    assert_eq!(stats.bundles, 13, "{stats:?}");
    let spine = HumanBone::from_name("LeftLowerArm").unwrap();
    for k in 0..13 {
        let r = receive(&receiver).unwrap();
        let at = r.time * 20.0;
        assert!(
            (at - k as f64 / 3.0).abs() < 1e-4,
            "bundle {k} at frame {at}"
        );
        let i = (at.floor() as usize).min(3);
        let expect = poses[i].rotations[spine.index()].slerp(
            poses[(i + 1).min(4)].rotations[spine.index()],
            at - i as f64,
        );
        let q = r.bones[spine.name()].1;
        let q = DQuat::from_xyzw(q.x, -q.y, -q.z, q.w);
        // (acos near 1 of f32 values: some 0.02° of noise)
        let angle = q.angle_between(expect).to_degrees();
        assert!(angle < 0.1, "bundle {k}: {angle}° from the slerp");
        if k % 3 != 0 {
            let from_a = q
                .angle_between(poses[i].rotations[spine.index()])
                .to_degrees();
            assert!(from_a > 1.0, "bundle {k} is frame {i} itself");
        }
    }
}
