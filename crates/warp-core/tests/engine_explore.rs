mod engine_common;
use engine_common::*;
use nalgebra::{Matrix3, Point3};
use warp_core::rollout::Engine;
use warp_core::scene::{ObjectParams, Scene};

struct Case { e: Engine, id: usize, seq: Vec<[f64; 12]>, rot: Matrix3<f64>, scale: f64 }

fn load(cfg: &str) -> Case {
    let file = std::env::var("CASE").unwrap_or("/tmp/exp/known0.json".into());
    let mut e = engine(cfg);
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(file).unwrap()).unwrap();
    let pts = |a: &serde_json::Value| -> Vec<Point3<f64>> {
        a.as_array().unwrap().iter().map(|p| Point3::new(p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap())).collect()
    };
    let pieces: Vec<Vec<Point3<f64>>> = v["pieces"].as_array().unwrap().iter().map(pts).collect();
    let id = e.register_object("b", &pieces, &pts(&v["surface"])).unwrap();
    let seq: Vec<[f64; 12]> = v["seq"].as_array().unwrap().iter().map(|r| {
        let r: Vec<f64> = r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        r.try_into().unwrap()
    }).collect();
    let rot = v["rotation"].as_array().unwrap();
    let mut m = Matrix3::zeros();
    for i in 0..3 { for j in 0..3 { m[(i, j)] = rot[i][j].as_f64().unwrap(); } }
    Case { e, id, seq, rot: m, scale: v["scale"].as_f64().unwrap() }
}

fn contacts(s: &Scene, e: &Engine) -> String {
    let w = s.world();
    let (_, ocs) = s.object_handles().unwrap();
    let mut out = Vec::new();
    for &hc in s.hand_colliders() {
        let h = &w.colliders[hc];
        let mut best = f32::INFINITY;
        for &oc in ocs {
            let o = &w.colliders[oc];
            if let Ok(Some(c)) = rapier3d::parry::query::contact(h.position(), h.shape(), o.position(), o.shape(), 0.01) {
                best = best.min(c.dist);
            }
        }
        if best.is_finite() {
            let li = (0..e.hand().links.len()).find(|&l| w.bodies[h.parent().unwrap()].position() == &s.link_pose_raw(l)).unwrap();
            out.push(format!("{}:{:.4}", &e.hand().links[li].name[3..], best));
        }
    }
    out.join(" ")
}

#[test]
#[ignore]
fn diag_static() {
    let c = load("{}");
    let tpl = c.e.template();
    let shape = c.e.objects().get(c.id, "x").unwrap().clone();
    for k in [0usize, 25, 29, 31, 34] {
        let mut s = Scene::new(tpl, &tpl.joint_targets(&c.seq[k]));
        s.place_object(&shape, &c.rot, &ObjectParams { scale: c.scale, mass: 0.02, friction: 20.0 });
        println!("frame {k}: {}", contacts(&s, &c.e));
    }
}

#[test]
#[ignore]
fn diag_run() {
    let cfg = std::env::var("CFG").unwrap_or("{}".into());
    let c = load(&cfg);
    let tpl = c.e.template();
    let shape = c.e.objects().get(c.id, "x").unwrap().clone();
    let mut s = Scene::new(tpl, &tpl.joint_targets(&c.seq[0]));
    for _ in 0..2 { s.step().unwrap(); }
    s.place_object(&shape, &c.rot, &ObjectParams { scale: c.scale, mass: 0.02, friction: 20.0 });
    for _ in 0..120 { s.step().unwrap(); }
    let from = std::env::var("FROM").map(|x| x.parse().unwrap()).unwrap_or(24);
    let to = std::env::var("TO").map(|x| x.parse().unwrap()).unwrap_or(36);
    let every = std::env::var("EVERY").map(|x| x.parse().unwrap()).unwrap_or(1);
    for k in 1..=to {
        s.set_targets(&tpl.joint_targets(&c.seq[k]));
        for sub in 0..6 {
            s.step().unwrap();
            if k >= from && (sub + 1) % every == 0 {
                let (ob, _) = s.object_handles().unwrap();
                let rb = &s.world().bodies[ob];
                let q = s.joint_positions();
                let t = tpl.joint_targets(&c.seq[k]);
                let fe: Vec<String> = [14, 15, 6, 8, 12, 10].iter().map(|&j| format!("{:+.2}", q[j] - t[j])).collect();
                println!("k{k}.{sub} obj ({:.3} {:.3} {:.4}) v ({:+.2} {:+.2} {:+.2}) ferr [{}] | {}", rb.translation().x, rb.translation().y, rb.translation().z,
                    rb.linvel().x, rb.linvel().y, rb.linvel().z, fe.join(" "), contacts(&s, &c.e));
            }
        }
    }
}

#[test]
#[ignore]
fn squeeze_scan() {
    use rapier3d::prelude::*;
    let nf: f32 = std::env::var("NF").map(|x| x.parse().unwrap()).unwrap_or(240.0);
    let zeta: f32 = std::env::var("ZETA").map(|x| x.parse().unwrap()).unwrap_or(1.0);
    let sub: usize = std::env::var("SUB").map(|x| x.parse().unwrap()).unwrap_or(4);
    let padm: f32 = std::env::var("PADM").map(|x| x.parse().unwrap()).unwrap_or(0.005);
    let asym: f32 = std::env::var("ASYM").map(|x| x.parse().unwrap()).unwrap_or(1.0);
    for force in [10.0f32, 100.0, 1000.0, 10000.0] {
        let mut params = IntegrationParameters::default();
        params.dt = 1.0 / 120.0;
        params.num_solver_iterations = sub;
        params.contact_softness = SpringCoefficients::new(nf, zeta);
        params.static_contact_softness = SpringCoefficients::new(nf, zeta);
        params.contact_recycling = false;
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        w.integration_parameters = params;
        let (bx, bc) = w.insert(RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.0, 1.0)).can_sleep(false),
            ColliderBuilder::cuboid(0.02, 0.02, 0.02).mass(0.02).friction(20.0).friction_combine_rule(CoefficientCombineRule::Max));
        let mut pads = vec![];
        for side in [-1.0f32, 1.0] {
            let start = side * 0.025;
            let root = w.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(start, 0.0, 1.0)));
            let (pad, pc) = w.insert(RigidBodyBuilder::dynamic().translation(Vector::new(start, 0.0, 1.0)).gravity_scale(0.0).can_sleep(false),
                ColliderBuilder::cuboid(0.005, 0.015, 0.015).mass(padm).friction(1.0).friction_combine_rule(CoefficientCombineRule::Max));
            let f = if side > 0.0 { force * asym } else { force };
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
                .motor_model(JointAxis::LinX, MotorModel::ForceBased)
                .set_motor(JointAxis::LinX, -side * 0.05, 0.0, 1.0e6, 20.0)
                .motor_max_force(JointAxis::LinX, f).build();
            w.multibody_joints.insert(root, pad, joint, true).unwrap();
            pads.push(pc);
        }
        let mut pen: f32 = 0.0; let mut maxv: f32 = 0.0;
        for i in 0..120 {
            w.step();
            if i > 60 {
                for &p in &pads {
                    let c = rapier3d::parry::query::contact(w.colliders[p].position(), w.colliders[p].shape(), w.colliders[bc].position(), w.colliders[bc].shape(), 0.1).unwrap();
                    pen = pen.max(c.map(|c| -c.dist).unwrap_or(-1.0));
                }
                maxv = maxv.max(w.bodies[bx].linvel().length());
            }
        }
        let t = w.bodies[bx].translation();
        println!("nf {nf} zeta {zeta} sub {sub} padm {padm} F {force}: pen {:.2} mm, box at ({:.4} {:.4} {:.4}) max|v| {:.3}", pen * 1e3, t.x, t.y, t.z, maxv);
    }
}
