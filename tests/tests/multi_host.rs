//! A field LAN on one machine: network namespaces for four camera PCs and
//! two team PCs, joined by veth pairs to a bridge in a "switch" namespace
//! (10.77.0.0/24, no route anywhere else). Each camera PC runs its own
//! `pcs up --cameras N --no-client` with its own shared-memory instance;
//! each team PC runs `pcs client`. Both clients receive all four cameras
//! over multicast, and killing one camera PC's `pcs up` costs only that
//! camera. Needs root and `ip`; otherwise it says SKIPPED and passes.

use std::process::Command;
use std::time::Duration;

use pcs_client::CameraEndpoint;
use pcs_tests::{
    Watched, pcs_bin, process_alive, remove_instance_domain, stale_resources, test_endpoints,
    unique_instance,
};

const CAMERAS: [u16; 4] = [1, 2, 3, 4];

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("running ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// The namespaces of one test run; all deleted on drop (their veths go
/// with them), pass or fail.
struct Lan {
    namespaces: Vec<String>,
}

impl Drop for Lan {
    fn drop(&mut self) {
        for ns in self.namespaces.iter().rev() {
            let _ = ip(&["netns", "del", ns]);
        }
    }
}

impl Lan {
    /// The switch: a bridge forwarding multicast to every port (no IGMP
    /// snooping, so no querier is needed).
    fn new(tag: &str) -> Result<Lan, String> {
        let switch = format!("{tag}sw");
        let lan = Lan {
            namespaces: Vec::new(),
        };
        let mut lan = lan;
        ip(&["netns", "add", &switch])?;
        lan.namespaces.push(switch.clone());
        ip(&["-n", &switch, "link", "add", "br0", "type", "bridge"])?;
        ip(&[
            "-n",
            &switch,
            "link",
            "set",
            "br0",
            "type",
            "bridge",
            "mcast_snooping",
            "0",
        ])?;
        ip(&["-n", &switch, "link", "set", "br0", "up"])?;
        Ok(lan)
    }

    /// A host `name` at 10.77.0.`octet`, cabled to the switch.
    fn host(&mut self, name: &str, octet: u8) -> Result<String, String> {
        let switch = self.namespaces[0].clone();
        ip(&["netns", "add", name])?;
        self.namespaces.push(name.to_string());
        let port = format!("p{octet}");
        ip(&[
            "-n", name, "link", "add", "eth0", "type", "veth", "peer", "name", &port, "netns",
            &switch,
        ])?;
        ip(&["-n", &switch, "link", "set", &port, "master", "br0"])?;
        ip(&["-n", &switch, "link", "set", &port, "up"])?;
        let addr = format!("10.77.0.{octet}");
        ip(&[
            "-n",
            name,
            "addr",
            "add",
            &format!("{addr}/24"),
            "dev",
            "eth0",
        ])?;
        ip(&["-n", name, "link", "set", "lo", "up"])?;
        ip(&["-n", name, "link", "set", "eth0", "up"])?;
        ip(&["-n", name, "route", "add", "224.0.0.0/4", "dev", "eth0"])?;
        Ok(addr)
    }
}

fn in_ns(ns: &str, args: &[String]) -> Command {
    let mut cmd = Command::new("ip");
    cmd.args(["netns", "exec", ns]).arg(pcs_bin()).args(args);
    cmd
}

fn endpoint_flags(endpoints: &[CameraEndpoint]) -> Vec<String> {
    endpoints
        .iter()
        .flat_map(|e| {
            [
                "--endpoint".to_string(),
                format!("{}={}:{}", e.camera_id, e.group, e.port),
            ]
        })
        .collect()
}

/// Runs `pcs client --json` on both team PCs for `seconds`, `during` in
/// between; returns their statistics.
fn clients(
    hosts: &[(String, String)],
    endpoints: &[CameraEndpoint],
    seconds: u32,
    during: impl FnOnce(),
) -> Vec<serde_json::Value> {
    let mut running: Vec<Watched> = hosts
        .iter()
        .map(|(ns, addr)| {
            let mut args = vec![
                "client".to_string(),
                "--json".into(),
                "--seconds".into(),
                seconds.to_string(),
                "--interface".into(),
                addr.clone(),
                "--cameras".into(),
                "1,2,3,4".into(),
            ];
            args.extend(endpoint_flags(endpoints));
            Watched::spawn_command(in_ns(ns, &args))
        })
        .collect();
    during();
    running
        .iter_mut()
        .map(|c| {
            let status = c
                .wait_exit(Duration::from_secs(u64::from(seconds) + 30))
                .expect("pcs client ends after --seconds");
            assert!(status.success(), "pcs client exited with {status}");
            let json = c.stdout_lines().last().cloned().expect("JSON statistics");
            serde_json::from_str(&json).expect("valid JSON")
        })
        .collect()
}

#[test]
fn two_team_pcs_receive_four_camera_pcs_over_a_bridged_lan() {
    let tag = format!("pcsmh{}", std::process::id() % 100_000);
    let mut lan = match Lan::new(&tag) {
        Ok(lan) => lan,
        Err(e) => {
            eprintln!(
                "SKIPPED: cannot build network namespaces here ({e}); multi-host test did not run"
            );
            return;
        }
    };
    let endpoints = test_endpoints(218, &CAMERAS);
    let mut ups = Vec::new();
    let mut instances = Vec::new();
    for &camera in &CAMERAS {
        let ns = format!("{tag}c{camera}");
        let addr = lan.host(&ns, camera as u8).expect("camera host");
        let instance = unique_instance(&format!("host{camera}"));
        let mut args = vec![
            "up".to_string(),
            "--cameras".into(),
            camera.to_string(),
            "--no-client".into(),
            "--no-view".into(),
            "--interface".into(),
            addr,
            "--instance".into(),
            instance.clone(),
        ];
        args.extend(endpoint_flags(
            &endpoints[usize::from(camera) - 1..usize::from(camera)],
        ));
        ups.push(Watched::spawn_command(in_ns(&ns, &args)));
        instances.push(instance);
    }
    let team: Vec<(String, String)> = [21u8, 22]
        .iter()
        .map(|&octet| {
            let ns = format!("{tag}t{octet}");
            let addr = lan.host(&ns, octet).expect("team host");
            (ns, addr)
        })
        .collect();
    // Time for every camera PC's stages to start.
    std::thread::sleep(Duration::from_secs(3));

    for (i, stats) in clients(&team, &endpoints, 6, || {}).iter().enumerate() {
        for camera in CAMERAS {
            let c = &stats["cameras"][camera.to_string()];
            eprintln!(
                "team PC {i}: camera {camera}: {} frames, {:.1} fps, {} missed",
                c["frames"], c["fps"], c["missed_frames"]
            );
            assert!(
                c["frames"].as_u64().unwrap_or(0) >= 60 && c["online"] == true,
                "team PC {i} does not receive camera {camera}: {c}"
            );
        }
    }

    // Camera PC 3 dies: only camera 3 goes.
    let third = ups[2].process.child.id();
    let stats = clients(&team, &endpoints, 8, || {
        std::thread::sleep(Duration::from_secs(3));
        ups[2]
            .process
            .child
            .kill()
            .expect("SIGKILL camera PC 3's pcs up");
    });
    for (i, stats) in stats.iter().enumerate() {
        for camera in CAMERAS {
            let c = &stats["cameras"][camera.to_string()];
            eprintln!(
                "after camera PC 3 died, team PC {i}: camera {camera}: {} frames, {:.1} fps, \
                 {} missed, online {}",
                c["frames"], c["fps"], c["missed_frames"], c["online"]
            );
            if camera == 3 {
                assert_eq!(c["online"], false, "camera 3 is gone: {c}");
            } else {
                assert_eq!(c["online"], true, "camera {camera}: {c}");
                assert!(
                    c["frames"].as_u64().unwrap_or(0) >= 200,
                    "camera {camera}: {c}"
                );
                // Losing camera PC 3 would cost the others seconds of
                // frames; a stray frame a stage dropped while twenty
                // processes share two cores is not its doing.
                let frames = c["frames"].as_u64().unwrap_or(0);
                let missed = c["missed_frames"].as_u64().unwrap_or(u64::MAX);
                assert!(missed * 100 <= frames, "camera {camera} missed frames: {c}");
            }
        }
    }
    let _ = ups[2].process.child.wait();
    assert!(!process_alive(third as i32), "camera PC 3's pcs up is gone");

    for (i, up) in ups.iter_mut().enumerate() {
        if i == 2 {
            continue;
        }
        let status = up
            .process
            .terminate(Duration::from_secs(15))
            .expect("pcs up stops");
        assert!(
            status.success(),
            "camera PC {} pcs up exited with {status}",
            i + 1
        );
    }
    std::thread::sleep(Duration::from_millis(500));
    for instance in &instances {
        let left = stale_resources(instance);
        assert!(left.is_empty(), "stale resources of {instance}: {left:?}");
        remove_instance_domain(instance);
    }
    drop(lan);
}
