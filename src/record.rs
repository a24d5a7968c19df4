//! `--record FILE.mcap`: a script's runs as an MCAP recording that Foxglove,
//! Lichtblick and Rerun open, in Foxglove's protobuf schemas (the `foxglove`
//! crate's message types, written by the `mcap` crate).
//!
//! | topic | schema | when |
//! |---|---|---|
//! | `/robot_description` | `std_msgs/String` (JSON) | once per arm: the URDF |
//! | `/tf` | `foxglove.FrameTransforms` | every cycle: each moving joint's child link in its parent (a hand without an arm: the gripper frame in the world) |
//! | `/tf_static` | `foxglove.FrameTransforms` | each run's start: the base in the world, each fixed joint's child link, the gripper (marker) frame on the tip, a held object in the gripper, each camera, each free object |
//! | `/scene` | `foxglove.SceneUpdate` | each run's start and end: link geometry (meshes embedded, once), jaws, obstacles, objects, markers, the set-point's goal markers, camera frusta |
//! | `/camera_C/calibration` | `foxglove.CameraCalibration` | each servo run's start |
//! | `/camera_C/image` | `foxglove.CompressedImage` (PNG) | every servo cycle: the camera's frame with the set-point drawn |
//! | `/camera_C/annotations` | `foxglove.ImageAnnotations` | every servo cycle: markers, error vectors to the set-point, the run and `‖e‖` |
//! | `/servo` | `vgrasp.ServoCycle` (protobuf, [`servo_schema`]) | every cycle: error, screw, joint rates, the QP's limit status, visible markers |
//! | `/log` | `foxglove.Log` | phases, grasp / release / contact events, each run's stop |
//!
//! Log time is the task's simulated time (`t = 0` at the script's start).
//!
//! **Why the markers are annotations, not pixels.** With points in the loop
//! there is no rendered image; a drawn 640 x 480 `RawImage` per cycle cost
//! 0.4 ms a frame (draw, encode, compress, checksum: it is 300 kB), five
//! times `pick_and_place.rhai`'s whole run. So each run's frame (black, the
//! set-point's squares, at the camera's true size, one bit a pixel) is a
//! PNG encoded once and sent every cycle, and each cycle's markers and
//! error vectors are `ImageAnnotations` over it, which Foxglove and
//! Lichtblick draw on the image panel (and the camera calibration lets them
//! draw the 3-D scene over it too).
//! The recording is written after the script has run, from each run's trace
//! and [`CellView`]; nothing of it reaches a run, so the JSON report is the
//! same bytes with and without it. The frames are the truth (the world's),
//! which is what a person wants to see; the markers drawn are what the
//! controller was delivered.

// Frame names keep their capital T (`world_T_grip`).
#![allow(non_snake_case)]
use crate::spool::Spool;
use foxglove::messages as fg;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use vgrasp_engine::collision::{Obstacle, ObstacleShape};
use vgrasp_engine::nalgebra::{Isometry3, Point3, Vector3};
use vgrasp_engine::robot::{GeometryRole, RobotModel, Shape};
use vgrasp_engine::scene::CellView;
use vgrasp_engine::sim::ServoRun;
use vgrasp_stdlib::Outcome;

/// The world frame's id.
const WORLD: &str = "world";
/// The gripper (marker) frame's id.
const GRIPPER: &str = "gripper";

/// The JSON schema of `/robot_description` (ROS's `std_msgs/String`).
const STRING_SCHEMA: &str = r#"{"type":"object","properties":{"data":{"type":"string"}}}"#;

/// Writes `outcome`'s runs, phases and events to `path` (atomically: a
/// failed write leaves `path` as it was).
pub fn write(path: &Path, outcome: &Outcome) -> Result<(), Box<dyn std::error::Error>> {
    vgrasp_stdlib::atomic::with_temporary(path, |tmp| record(tmp, outcome))
}

fn record(path: &Path, outcome: &Outcome) -> Result<(), Box<dyn std::error::Error>> {
    // The file system's work runs on the spool's thread, beside the encoding.
    let spool = Spool::new(std::fs::File::create(path)?)?;
    // Uncompressed chunks: LZ4 halved the file (2 MB for pick_and_place)
    // and doubled the cost of recording it.
    // No CRCs (MCAP's zero: "not computed"; readers skip the check): the
    // file is written once, locally, and checksumming its 2 MB cost a
    // tenth of the recording.
    let writer = mcap::WriteOptions::new()
        .compression(None)
        .calculate_chunk_crcs(false)
        .calculate_data_section_crc(false)
        .create(spool)?;
    let mut rec = Recorder::new(Out { writer, buf: Vec::new(), sequence: 0, schemas: BTreeMap::new() })?;
    for item in timeline(outcome) {
        rec.emit(outcome, &item)?;
    }
    rec.out.writer.finish()?;
    rec.out.writer.into_inner().finish()?;
    Ok(())
}

/// One thing to write, at a task time.
enum Item {
    /// A run's start: its scene, its cameras' calibration.
    Start(usize),
    /// Trace row `row` of run `run`.
    Cycle { run: usize, row: usize },
    /// A run's end: where the free objects ended, why it stopped.
    End(usize),
    /// A `/log` line.
    Log { level: fg::log::Level, name: &'static str, text: String },
}

/// Everything to write, in time order; at equal times a phase's start
/// first, then the runs (a run's start, its cycles, its end), the events,
/// and a phase's end last.
fn timeline(outcome: &Outcome) -> Vec<(u64, Item)> {
    const PHASE_START: u8 = 0;
    const RUN: u8 = 1;
    const EVENT: u8 = 2;
    const PHASE_END: u8 = 3;
    let mut items = Vec::new();
    for (i, run) in outcome.runs.iter().enumerate() {
        items.push((ns(run.start_s), RUN, Item::Start(i)));
        for (k, row) in run.trace.iter().enumerate() {
            items.push((ns(run.start_s + row.t_s), RUN, Item::Cycle { run: i, row: k }));
        }
        items.push((ns(run.start_s + run.sim_time_s), RUN, Item::End(i)));
    }
    for p in &outcome.phases {
        let (level, text) = match &p.reason {
            None => (fg::log::Level::Info, format!("phase '{}' ok after {} attempt(s)", p.name, p.attempts)),
            Some(why) => (fg::log::Level::Error, format!("phase '{}' failed: {why}", p.name)),
        };
        let start = format!("phase '{}' starts", p.name);
        items.push((ns(p.start_s), PHASE_START, Item::Log { level: fg::log::Level::Info, name: "phase", text: start }));
        items.push((ns(p.end_s), PHASE_END, Item::Log { level, name: "phase", text }));
    }
    for e in &outcome.events {
        let level = if e.ok { fg::log::Level::Info } else { fg::log::Level::Warning };
        let text = format!("{} '{}': {}", e.kind, e.object, e.detail);
        items.push((ns(e.t_s), EVENT, Item::Log { level, name: e.kind, text }));
    }
    // Stable: within a rank, the order above.
    items.sort_by_key(|(t, rank, _)| (*t, *rank));
    items.into_iter().map(|(t, _, item)| (t, item)).collect()
}

/// Seconds of task time as MCAP nanoseconds.
fn ns(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

/// The MCAP writer, a reused message buffer, and the schemas written.
///
/// Messages go straight to the `mcap` writer, encoded by prost into one
/// reused buffer: through the `foxglove` crate's channels and sinks they
/// cost twice as much (a stack buffer per message, a sink set, a lock), and
/// a recording has several messages a cycle. The `foxglove` crate gives the
/// message types and their schemas (file descriptor sets).
struct Out {
    writer: mcap::Writer<Spool>,
    buf: Vec<u8>,
    sequence: u32,
    /// Schema id by name.
    schemas: BTreeMap<String, u16>,
}

type Written = Result<(), mcap::McapError>;

impl Out {
    /// A channel of Foxglove message type `T` (protobuf).
    fn channel<T: foxglove::Encode>(&mut self, topic: &str) -> Result<u16, mcap::McapError> {
        let id = match T::get_schema() {
            Some(s) => self.schema(&s.name, &s.encoding, &s.data)?,
            None => 0,
        };
        self.writer.add_channel(id, topic, &T::get_message_encoding(), &BTreeMap::new())
    }

    /// A protobuf channel of our own: `name`'s file descriptor set.
    fn proto_channel(&mut self, topic: &str, name: &str, descriptor: &[u8]) -> Result<u16, mcap::McapError> {
        let id = self.schema(name, "protobuf", descriptor)?;
        self.writer.add_channel(id, topic, "protobuf", &BTreeMap::new())
    }

    /// A JSON channel with a JSON schema.
    fn json_channel(&mut self, topic: &str, name: &str, schema: &str) -> Result<u16, mcap::McapError> {
        let id = self.schema(name, "jsonschema", schema.as_bytes())?;
        self.writer.add_channel(id, topic, "json", &BTreeMap::new())
    }

    fn schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> Result<u16, mcap::McapError> {
        if let Some(id) = self.schemas.get(name) {
            return Ok(*id);
        }
        let id = self.writer.add_schema(name, encoding, data)?;
        self.schemas.insert(name.to_string(), id);
        Ok(id)
    }

    /// Writes `msg` on `channel` at `t_ns`.
    fn write(&mut self, channel: u16, t_ns: u64, msg: &impl prost::Message) -> Written {
        let mut buf = std::mem::take(&mut self.buf);
        // Into a slice of the reused buffer: prost's byte-at-a-time writes
        // into a slice cost a fraction of its writes into a Vec (each a
        // capacity check and a length update). A message too long for the
        // buffer grows it to the message's length.
        let len = msg.encoded_len();
        if buf.len() < len {
            buf.resize(len, 0);
        }
        let mut room = &mut buf[..len];
        // The slice has exactly the room the message needs.
        let _ = msg.encode(&mut room);
        let written = self.raw(channel, t_ns, &buf[..len]);
        self.buf = buf;
        written
    }

    fn raw(&mut self, channel: u16, t_ns: u64, data: &[u8]) -> Written {
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.writer.write_to_known_channel(&header, data)
    }
}

/// The channels, and what is written once.
struct Recorder {
    out: Out,
    tf: u16,
    tf_static: u16,
    scene: u16,
    log: u16,
    servo: u16,
    robot_description: u16,
    /// Per camera index: calibration, image, annotations.
    cameras: Vec<CameraChannels>,
    /// Arms whose URDF and link geometry were written.
    arms_written: Vec<Arc<RobotModel>>,
    /// Entities of the last run's scene (deleted when the next begins).
    run_entities: Vec<String>,
    /// A `/servo` message, reused.
    servo_msg: ServoCycle,
    /// A `/tf` message and an annotation set, reused.
    tf_msg: fg::FrameTransforms,
    annotations_msg: fg::ImageAnnotations,
    t_ns: u64,
}

/// One `/servo` message: protobuf `vgrasp.ServoCycle`, described by
/// [`servo_schema`] (a viewer decodes it from the descriptor in the file).
/// Protobuf rather than JSON: writing each cycle's sixteen numbers as JSON
/// text was a sixth of the recording's instructions.
#[derive(Clone, PartialEq, prost::Message)]
struct ServoCycle {
    #[prost(uint32, tag = "1")]
    run: u32,
    #[prost(string, tag = "2")]
    label: String,
    #[prost(uint32, tag = "3")]
    cycle: u32,
    #[prost(double, tag = "4")]
    t_s: f64,
    /// Absent when no error was measured (no marker seen).
    #[prost(double, optional, tag = "5")]
    error_px: Option<f64>,
    #[prost(uint32, tag = "6")]
    visible: u32,
    /// `[v; w]`, the camera frame's screw.
    #[prost(double, repeated, tag = "7")]
    screw: Vec<f64>,
    /// The commanded joint rates.
    #[prost(double, repeated, tag = "8")]
    joint_rates: Vec<f64>,
    /// A joint limit bound the QP's rates.
    #[prost(bool, tag = "9")]
    limits_bound: bool,
}

/// `vgrasp.ServoCycle`'s file descriptor set (proto3), as MCAP's protobuf
/// schema encoding wants it; the fields of [`ServoCycle`], by number.
fn servo_schema() -> Vec<u8> {
    use prost::Message as _;
    use prost_types::field_descriptor_proto::{Label, Type};
    use prost_types::{
        DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet, OneofDescriptorProto,
    };
    let field = |name: &str, number: i32, ty: Type, label: Label| FieldDescriptorProto {
        name: Some(name.into()),
        number: Some(number),
        label: Some(label as i32),
        r#type: Some(ty as i32),
        json_name: Some(name.into()),
        ..Default::default()
    };
    // proto3 `optional`: a synthetic one-field oneof gives it presence.
    let error_px = FieldDescriptorProto {
        oneof_index: Some(0),
        proto3_optional: Some(true),
        ..field("error_px", 5, Type::Double, Label::Optional)
    };
    let message = DescriptorProto {
        name: Some("ServoCycle".into()),
        field: vec![
            field("run", 1, Type::Uint32, Label::Optional),
            field("label", 2, Type::String, Label::Optional),
            field("cycle", 3, Type::Uint32, Label::Optional),
            field("t_s", 4, Type::Double, Label::Optional),
            error_px,
            field("visible", 6, Type::Uint32, Label::Optional),
            field("screw", 7, Type::Double, Label::Repeated),
            field("joint_rates", 8, Type::Double, Label::Repeated),
            field("limits_bound", 9, Type::Bool, Label::Optional),
        ],
        oneof_decl: vec![OneofDescriptorProto { name: Some("_error_px".into()), ..Default::default() }],
        ..Default::default()
    };
    let file = FileDescriptorProto {
        name: Some("vgrasp/ServoCycle.proto".into()),
        package: Some("vgrasp".into()),
        message_type: vec![message],
        syntax: Some("proto3".into()),
        ..Default::default()
    };
    FileDescriptorSet { file: vec![file] }.encode_to_vec()
}

struct CameraChannels {
    calibration: u16,
    image: u16,
    annotations: u16,
    /// This run's frame: a PNG message, restamped each cycle.
    frame: fg::CompressedImage,
}

impl Recorder {
    fn new(mut out: Out) -> Result<Self, mcap::McapError> {
        Ok(Recorder {
            tf: out.channel::<fg::FrameTransforms>("/tf")?,
            tf_static: out.channel::<fg::FrameTransforms>("/tf_static")?,
            scene: out.channel::<fg::SceneUpdate>("/scene")?,
            log: out.channel::<fg::Log>("/log")?,
            servo: out.proto_channel("/servo", "vgrasp.ServoCycle", &servo_schema())?,
            robot_description: out.json_channel("/robot_description", "std_msgs/String", STRING_SCHEMA)?,
            out,
            cameras: Vec::new(),
            arms_written: Vec::new(),
            run_entities: Vec::new(),
            servo_msg: ServoCycle::default(),
            tf_msg: fg::FrameTransforms::default(),
            annotations_msg: fg::ImageAnnotations::default(),
            t_ns: 0,
        })
    }

    /// Camera `c`'s channels (made on first use).
    fn camera(&mut self, c: usize) -> Result<&mut CameraChannels, mcap::McapError> {
        while self.cameras.len() <= c {
            let n = self.cameras.len();
            let channels = CameraChannels {
                calibration: self.out.channel::<fg::CameraCalibration>(&format!("/camera_{n}/calibration"))?,
                image: self.out.channel::<fg::CompressedImage>(&format!("/camera_{n}/image"))?,
                annotations: self.out.channel::<fg::ImageAnnotations>(&format!("/camera_{n}/annotations"))?,
                frame: fg::CompressedImage::default(),
            };
            self.cameras.push(channels);
        }
        Ok(&mut self.cameras[c])
    }

    fn emit(&mut self, outcome: &Outcome, (t_ns, item): &(u64, Item)) -> Result<(), Box<dyn std::error::Error>> {
        self.t_ns = *t_ns;
        match item {
            Item::Start(i) => self.start(*i, &outcome.runs[*i])?,
            Item::Cycle { run, row } => self.cycle(*run, &outcome.runs[*run], *row)?,
            Item::End(i) => self.end(&outcome.runs[*i])?,
            Item::Log { level, name, text } => self.log(*level, name, text)?,
        }
        Ok(())
    }

    fn stamp(&self) -> Option<fg::Timestamp> {
        Some(fg::Timestamp::new((self.t_ns / 1_000_000_000) as u32, (self.t_ns % 1_000_000_000) as u32))
    }

    fn log(&mut self, level: fg::log::Level, name: &str, text: &str) -> Written {
        let msg = fg::Log {
            timestamp: self.stamp(),
            level: level as i32,
            message: text.to_string(),
            name: name.to_string(),
            file: String::new(),
            line: 0,
        };
        self.out.write(self.log, self.t_ns, &msg)
    }

    fn start(&mut self, index: usize, run: &ServoRun) -> Result<(), Box<dyn std::error::Error>> {
        let Some(view) = run.view.as_deref() else { return Ok(()) };
        let mut update = fg::SceneUpdate::default();
        // Foxglove deletes the matching entities older than the deletion's
        // timestamp: now.
        let now = self.stamp();
        for id in self.run_entities.drain(..) {
            update.deletions.push(fg::SceneEntityDeletion {
                timestamp: now,
                r#type: fg::scene_entity_deletion::Type::MatchingId as i32,
                id,
            });
        }
        if let Some(arm) = &view.arm {
            if !self.arms_written.iter().any(|m| Arc::ptr_eq(m, &arm.model) || **m == *arm.model) {
                self.arms_written.push(arm.model.clone());
                let text = serde_json::json!({ "data": arm.model.urdf() }).to_string();
                self.out.raw(self.robot_description, self.t_ns, text.as_bytes())?;
                update.entities.extend(link_entities(&arm.model));
            }
        }
        // Frames that stand still through the run, once at its start.
        let mut tf = fg::FrameTransforms::default();
        if let Some(arm) = &view.arm {
            let links = arm.model.links();
            tf.transforms.push(transform(WORLD, &links[0], &arm.world_T_base, self.stamp()));
            for (i, joint) in arm.model.joints().iter().enumerate().filter(|(_, j)| j.q_index.is_none()) {
                // No variable: a fixed joint (mimic followers share their
                // leader's variable and stay on /tf).
                tf.transforms.push(transform(
                    &links[i],
                    &links[i + 1],
                    &joint.parent_T_child(joint.offset),
                    self.stamp(),
                ));
            }
        }
        if let Some(arm) = &view.arm {
            // The markers ride on the tip, and a held part in the jaws: both
            // stand still on their parents through a run.
            tf.transforms.push(transform(arm.model.tip_link(), GRIPPER, &arm.tip_T_grip, self.stamp()));
            if let Some(h) = &view.held {
                tf.transforms.push(transform(GRIPPER, &object_frame(&h.object.name), &h.grip_T_obj, self.stamp()));
            }
        }
        for (c, s) in view.cameras.iter().enumerate() {
            tf.transforms.push(transform(WORLD, &camera_frame(c), &s.camera.world_T_cam, self.stamp()));
        }
        for o in &view.free {
            tf.transforms.push(transform(WORLD, &object_frame(&o.name), &o.world_T_obj, self.stamp()));
        }
        self.out.write(self.tf_static, self.t_ns, &tf)?;
        let entities = run_entities(view, index, self.stamp());
        self.run_entities = entities.iter().map(|e| e.id.clone()).collect();
        update.entities.extend(entities);
        self.out.write(self.scene, self.t_ns, &update)?;
        for (c, sensor) in view.cameras.iter().enumerate() {
            let k = sensor.camera.intrinsics;
            let d = sensor.distortion;
            let msg = fg::CameraCalibration {
                timestamp: self.stamp(),
                frame_id: camera_frame(c),
                width: k.width as u32,
                height: k.height as u32,
                distortion_model: "plumb_bob".into(),
                d: vec![d.k1, d.k2, 0.0, 0.0, 0.0],
                k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
                r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: vec![k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            };
            let channel = self.camera(c)?.calibration;
            self.out.write(channel, self.t_ns, &msg)?;
        }
        for (c, image) in run.images.iter().enumerate() {
            let (w, h) = (image.width as usize, image.height as usize);
            self.camera(c)?.frame = fg::CompressedImage {
                timestamp: None,
                frame_id: camera_frame(c),
                data: setpoint_frame(w, h, &image.setpoint)?.into(),
                format: "png".into(),
            };
        }
        Ok(())
    }

    fn end(&mut self, run: &ServoRun) -> Written {
        let level = if run.converged { fg::log::Level::Info } else { fg::log::Level::Warning };
        let mut text = format!("run '{}' stopped: {} after {} cycles", run.label, run.stop_reason.as_str(), run.steps);
        if let Some(d) = &run.stop_detail {
            text.push_str(&format!(" ({d})"));
        }
        self.log(level, "run", &text)?;
        if run.free_objects.is_empty() {
            return Ok(());
        }
        let mut update = fg::SceneUpdate::default();
        for o in &run.free_objects {
            if let Some(e) = object_entity(o, WORLD, &o.world_T_obj, self.stamp()) {
                update.entities.push(e);
            }
        }
        self.out.write(self.scene, self.t_ns, &update)
    }

    fn cycle(&mut self, index: usize, run: &ServoRun, row: usize) -> Result<(), Box<dyn std::error::Error>> {
        let trace = &run.trace[row];
        let (t, stamp) = (self.t_ns, self.stamp());
        // One message reused cycle after cycle: its frame names stay put.
        let mut tf = std::mem::take(&mut self.tf_msg);
        let mut n = 0;
        match run.view.as_deref().and_then(|v| v.arm.as_ref()) {
            // The moving joints; the fixed ones, the gripper on the tip and
            // a held part are on /tf_static.
            Some(arm) => {
                let links = arm.model.links();
                let q = run.trace_joints(row).unwrap_or(&[]);
                for (i, joint) in arm.model.joints().iter().enumerate() {
                    if let Some(&q) = joint.q_index.and_then(|k| q.get(k)) {
                        let parent_T_child = joint.parent_T_child(joint.scale * q + joint.offset);
                        set_transform(&mut tf.transforms, &mut n, &links[i], &links[i + 1], &parent_T_child, stamp);
                    }
                }
            }
            // A hand without an arm: the gripper itself moves in the world.
            None => set_transform(&mut tf.transforms, &mut n, WORLD, GRIPPER, &trace.world_T_grip(), stamp),
        }
        tf.transforms.truncate(n);
        let written = self.out.write(self.tf, t, &tf);
        self.tf_msg = tf;
        written?;

        let mut msg = std::mem::take(&mut self.servo_msg);
        msg.run = index as u32;
        msg.label.clear();
        msg.label.push_str(&run.label);
        msg.cycle = trace.step as u32;
        msg.t_s = trace.t_s;
        msg.error_px = trace.error_px.is_finite().then_some(trace.error_px);
        msg.visible = trace.visible as u32;
        msg.screw.clear();
        msg.screw.extend_from_slice(&trace.screw);
        msg.joint_rates.clear();
        msg.joint_rates.extend_from_slice(run.trace_rates(row).unwrap_or(&[]));
        msg.limits_bound = trace.limits_bound;
        let written = self.out.write(self.servo, t, &msg);
        self.servo_msg = msg;
        written?;

        for (c, image) in run.images.iter().enumerate() {
            let mut annotations = std::mem::take(&mut self.annotations_msg);
            annotate(&mut annotations, image, row, &run.label, trace.error_px, stamp);
            let channels = self.camera(c)?;
            let (image_channel, annotations_channel) = (channels.image, channels.annotations);
            // The run's frame, its bytes shared, restamped.
            channels.frame.timestamp = stamp;
            let msg = std::mem::take(&mut channels.frame);
            let written = self.out.write(image_channel, t, &msg);
            self.camera(c)?.frame = msg;
            written?;
            let written = self.out.write(annotations_channel, t, &annotations);
            self.annotations_msg = annotations;
            written?;
        }
        Ok(())
    }
}

fn camera_frame(c: usize) -> String {
    format!("camera_{c}")
}

fn object_frame(name: &str) -> String {
    format!("object/{name}")
}

/// Sets transform `*n` of `v` (appending one if needed), then counts it.
fn set_transform(
    v: &mut Vec<fg::FrameTransform>,
    n: &mut usize,
    parent: &str,
    child: &str,
    parent_T_child: &Isometry3<f64>,
    t: Option<fg::Timestamp>,
) {
    if *n == v.len() {
        v.push(fg::FrameTransform::default());
    }
    let f = &mut v[*n];
    for (id, name) in [(&mut f.parent_frame_id, parent), (&mut f.child_frame_id, child)] {
        if id != name {
            id.clear();
            id.push_str(name);
        }
    }
    let (p, q) = (parent_T_child.translation.vector, parent_T_child.rotation.coords);
    f.timestamp = t;
    f.translation = Some(fg::Vector3 { x: p.x, y: p.y, z: p.z });
    f.rotation = Some(fg::Quaternion { x: q.x, y: q.y, z: q.z, w: q.w });
    *n += 1;
}

fn transform(
    parent: &str,
    child: &str,
    parent_T_child: &Isometry3<f64>,
    t: Option<fg::Timestamp>,
) -> fg::FrameTransform {
    let (p, q) = (parent_T_child.translation.vector, parent_T_child.rotation.coords);
    fg::FrameTransform {
        timestamp: t,
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(fg::Vector3 { x: p.x, y: p.y, z: p.z }),
        rotation: Some(fg::Quaternion { x: q.x, y: q.y, z: q.z, w: q.w }),
    }
}

fn pose(p: &Isometry3<f64>) -> Option<fg::Pose> {
    let (t, q) = (p.translation.vector, p.rotation.coords);
    Some(fg::Pose {
        position: Some(fg::Vector3 { x: t.x, y: t.y, z: t.z }),
        orientation: Some(fg::Quaternion { x: q.x, y: q.y, z: q.z, w: q.w }),
    })
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<fg::Color> {
    Some(fg::Color { r, g, b, a })
}

fn size(v: &Vector3<f64>) -> Option<fg::Vector3> {
    Some(fg::Vector3 { x: v.x, y: v.y, z: v.z })
}

fn entity(id: String, frame_id: &str, t: Option<fg::Timestamp>) -> fg::SceneEntity {
    fg::SceneEntity { timestamp: t, frame_id: frame_id.into(), id, frame_locked: true, ..Default::default() }
}

/// The arm's link geometry, each on its link frame (visual if the link has
/// any, else collision); meshes embedded as their files' bytes.
fn link_entities(model: &RobotModel) -> Vec<fg::SceneEntity> {
    let grey = color(0.75, 0.75, 0.78, 1.0);
    let mut out = Vec::new();
    for link in model.links() {
        let geoms: Vec<_> = model.geometry().iter().filter(|g| &g.link == link).collect();
        let visual = geoms.iter().any(|g| g.role == GeometryRole::Visual);
        let mut e = entity(format!("link/{link}"), link, None);
        for g in geoms.iter().filter(|g| (g.role == GeometryRole::Visual) == visual) {
            let at = pose(&g.link_T_geom);
            match &g.shape {
                Shape::Box { size: s } => e.cubes.push(fg::CubePrimitive { pose: at, size: size(s), color: grey }),
                Shape::Sphere { radius } => e.spheres.push(fg::SpherePrimitive {
                    pose: at,
                    size: size(&Vector3::repeat(2.0 * radius)),
                    color: grey,
                }),
                Shape::Cylinder { radius, length } | Shape::Capsule { radius, length } => {
                    e.cylinders.push(fg::CylinderPrimitive {
                        pose: at,
                        size: size(&Vector3::new(2.0 * radius, 2.0 * radius, *length)),
                        bottom_scale: 1.0,
                        top_scale: 1.0,
                        color: grey,
                    })
                }
                Shape::Mesh { path, scale, found, .. } => {
                    let media = match path.extension().and_then(|x| x.to_str()).map(str::to_ascii_lowercase).as_deref()
                    {
                        Some("stl") => "model/stl",
                        Some("dae") => "model/vnd.collada+xml",
                        Some("obj") => "model/obj",
                        Some("glb") => "model/gltf-binary",
                        _ => continue,
                    };
                    let Some(data) = found.then(|| std::fs::read(path).ok()).flatten() else { continue };
                    e.models.push(fg::ModelPrimitive {
                        pose: at,
                        scale: size(scale),
                        color: grey,
                        override_color: false,
                        url: String::new(),
                        media_type: media.into(),
                        data: data.into(),
                    });
                }
            }
        }
        if !(e.cubes.is_empty() && e.spheres.is_empty() && e.cylinders.is_empty() && e.models.is_empty()) {
            out.push(e);
        }
    }
    out
}

/// A run's own entities: jaws, obstacles, objects, markers, goal markers,
/// camera frusta.
fn run_entities(view: &CellView, run: usize, t: Option<fg::Timestamp>) -> Vec<fg::SceneEntity> {
    let mut out = Vec::new();
    if let Some(arm) = &view.arm {
        let gap = view.held.as_ref().map_or(arm.gripper.opening, |h| h.object.width.min(arm.gripper.opening));
        let tip = arm.model.tip_link();
        let mut e = entity(format!("run{run}/jaws"), tip, t);
        for s in arm.gripper.solids(gap) {
            e.cubes.push(fg::CubePrimitive {
                pose: pose(&s.tip_T_box),
                size: size(&s.size),
                color: color(0.3, 0.3, 0.35, 1.0),
            });
        }
        out.push(e);
    }
    for (k, o) in view.obstacles.iter().enumerate() {
        out.push(obstacle_entity(o, format!("run{run}/obstacle/{k}/{}", o.name), t));
    }
    for o in &view.free {
        out.extend(object_entity(o, WORLD, &o.world_T_obj, t));
    }
    if let Some(h) = &view.held {
        out.extend(object_entity(&h.object, GRIPPER, &h.grip_T_obj, t));
    }
    let mut markers = entity(format!("run{run}/markers"), GRIPPER, t);
    for p in view.markers.points() {
        markers.spheres.push(ball(p, 0.008, color(1.0, 0.55, 0.0, 1.0)));
    }
    out.push(markers);
    if let Some(goal) = &view.world_T_goal {
        let mut e = entity(format!("run{run}/goal"), WORLD, t);
        for p in view.markers.points() {
            e.spheres.push(ball(&(goal * p), 0.008, color(0.1, 0.8, 0.2, 0.5)));
        }
        out.push(e);
    }
    for (c, s) in view.cameras.iter().enumerate() {
        let k = s.camera.intrinsics;
        let depth = 0.15;
        let corner =
            |u: f64, v: f64| fg::Point3 { x: (u - k.cx) / k.fx * depth, y: (v - k.cy) / k.fy * depth, z: depth };
        let o = fg::Point3 { x: 0.0, y: 0.0, z: 0.0 };
        let cs = [corner(0.0, 0.0), corner(k.width, 0.0), corner(k.width, k.height), corner(0.0, k.height)];
        let mut points = Vec::new();
        for i in 0..4 {
            points.extend([o, cs[i], cs[i], cs[(i + 1) % 4]]);
        }
        let mut e = entity(format!("run{run}/frustum/{c}"), &camera_frame(c), t);
        e.lines.push(line_list(points, color(0.2, 0.4, 1.0, 1.0)));
        out.push(e);
    }
    out
}

/// Segments `points[0]-points[1]`, `points[2]-points[3]`, ... in their
/// entity's frame, 2 px wide whatever the zoom.
fn line_list(points: Vec<fg::Point3>, c: Option<fg::Color>) -> fg::LinePrimitive {
    fg::LinePrimitive {
        r#type: fg::line_primitive::Type::LineList as i32,
        pose: pose(&Isometry3::identity()),
        thickness: 2.0,
        scale_invariant: true,
        points,
        color: c,
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn ball(p: &Point3<f64>, radius: f64, c: Option<fg::Color>) -> fg::SpherePrimitive {
    fg::SpherePrimitive {
        pose: pose(&Isometry3::translation(p.x, p.y, p.z)),
        size: size(&Vector3::repeat(2.0 * radius)),
        color: c,
    }
}

fn obstacle_entity(o: &Obstacle, id: String, t: Option<fg::Timestamp>) -> fg::SceneEntity {
    let mut e = entity(id, WORLD, t);
    let (at, c) = (pose(&o.world_T_obstacle), color(0.55, 0.45, 0.35, 0.6));
    match o.shape {
        ObstacleShape::Box { size: s } => e.cubes.push(fg::CubePrimitive { pose: at, size: size(&s), color: c }),
        ObstacleShape::Sphere { radius } => {
            e.spheres.push(fg::SpherePrimitive { pose: at, size: size(&Vector3::repeat(2.0 * radius)), color: c })
        }
        ObstacleShape::Cylinder { radius, length } => e.cylinders.push(fg::CylinderPrimitive {
            pose: at,
            size: size(&Vector3::new(2.0 * radius, 2.0 * radius, length)),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: c,
        }),
    }
    e
}

/// An object's solid and feature points, in `frame` at `frame_T_obj`; the
/// entity keeps one id per object, so a later update moves it.
fn object_entity(
    o: &vgrasp_engine::scene::Object,
    frame: &str,
    frame_T_obj: &Isometry3<f64>,
    t: Option<fg::Timestamp>,
) -> Option<fg::SceneEntity> {
    let (obj_T_box, s) = o.solid().ok()?;
    let mut e = entity(format!("object/{}", o.name), frame, t);
    e.cubes.push(fg::CubePrimitive {
        pose: pose(&(frame_T_obj * obj_T_box)),
        size: size(&s),
        color: color(0.2, 0.5, 0.9, 0.5),
    });
    // The feature points as one line list of 3 mm crosses (a sphere each
    // is a pose, a size and a colour apiece: ten times the bytes).
    let mut points = Vec::with_capacity(o.points.len() * 6);
    for p in &o.points {
        let p = frame_T_obj * p;
        for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
            for end in [p - axis * 0.0015, p + axis * 0.0015] {
                points.push(fg::Point3 { x: end.x, y: end.y, z: end.z });
            }
        }
    }
    e.lines.push(line_list(points, color(0.95, 0.95, 0.2, 1.0)));
    Some(e)
}

/// A run's camera frame as a 1-bit PNG: black, the set-point's squares
/// (11 px) white. (One bit a pixel: an eighth of the bytes to deflate.)
///
/// The image is sent every servo cycle, so its size counts. The png crate
/// deflates row by row, and fdeflate (its fast mode: runs of zeros, fixed
/// codes) then pays a few bytes a row, 1.7 kB for 640 x 480; flate2's
/// levels pay a call a row and 0.5 M instructions to set up. So the rows,
/// unfiltered, go to fdeflate in one call, one run of zeros crossing rows,
/// and png writes them as the IDAT chunk.
fn setpoint_frame(w: usize, h: usize, setpoint: &[[f64; 2]]) -> Result<Vec<u8>, png::EncodingError> {
    // Each row: filter type 0 (none), then the row's bits.
    let stride = 1 + w.div_ceil(8);
    let mut rows = vec![0u8; stride * h];
    let mut put = |u: i64, v: i64| {
        if (0..w as i64).contains(&u) && (0..h as i64).contains(&v) {
            rows[v as usize * stride + 1 + u as usize / 8] |= 0x80 >> (u % 8);
        }
    };
    for s in setpoint.iter().filter(|s| s[0].is_finite() && s[1].is_finite()) {
        let (u, v) = (s[0].round() as i64, s[1].round() as i64);
        for d in -5..=5 {
            for (du, dv) in [(d, -5), (d, 5), (-5, d), (5, d)] {
                put(u + du, v + dv);
            }
        }
    }
    let idat = fdeflate::compress_to_vec(&rows);
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, w as u32, h as u32);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::One);
    let mut writer = encoder.write_header()?;
    writer.write_chunk(png::chunk::IDAT, &idat)?;
    writer.finish()?;
    Ok(out)
}

/// `pixels` (`mono8`, `w x h`, row-major) as PNG.
pub fn png_bytes(pixels: &[u8], w: usize, h: usize) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, w as u32, h as u32);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(pixels)?;
    writer.finish()?;
    Ok(out)
}

/// Cycle `row`'s annotations of `image`, into `out` (reused: its vectors
/// keep their room): the markers seen (points, 8 px), error vectors (marker
/// to set-point; the set-point itself is drawn in the frame) and a caption.
fn annotate(
    out: &mut fg::ImageAnnotations,
    image: &vgrasp_engine::sim::ImageTrace,
    row: usize,
    label: &str,
    error_px: f64,
    t: Option<fg::Timestamp>,
) {
    use std::fmt::Write as _;
    if out.points.len() != 2 || out.texts.len() != 1 {
        let points = |kind: fg::points_annotation::Type, c| fg::PointsAnnotation {
            r#type: kind as i32,
            outline_color: c,
            thickness: 8.0,
            ..Default::default()
        };
        out.points = vec![
            points(fg::points_annotation::Type::Points, color(1.0, 0.55, 0.0, 1.0)),
            points(fg::points_annotation::Type::LineList, color(1.0, 0.2, 0.2, 1.0)),
        ];
        out.texts = vec![fg::TextAnnotation {
            position: Some(fg::Point2 { x: 8.0, y: 20.0 }),
            font_size: 16.0,
            text_color: color(1.0, 1.0, 1.0, 1.0),
            background_color: color(0.0, 0.0, 0.0, 0.6),
            ..Default::default()
        }];
    }
    out.timestamp = t;
    let [markers, errors] = &mut out.points[..] else { return };
    markers.timestamp = t;
    errors.timestamp = t;
    markers.points.clear();
    errors.points.clear();
    for (j, s) in image.setpoint.iter().enumerate() {
        let Some(m) = image.pixel(row, j).filter(|m| m[0].is_finite() && m[1].is_finite()) else { continue };
        let m = fg::Point2 { x: m[0], y: m[1] };
        markers.points.push(m);
        errors.points.extend([m, fg::Point2 { x: s[0], y: s[1] }]);
    }
    let caption = &mut out.texts[0];
    caption.timestamp = t;
    caption.text.clear();
    let _ = match error_px.is_finite() {
        true => write!(caption.text, "{label}: |e| = {error_px:.2} px"),
        false => write!(caption.text, "{label}"),
    };
}
