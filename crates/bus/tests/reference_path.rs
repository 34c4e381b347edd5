//! The reference path service on a bus of its own (its own iceoryx2 prefix and root path):
//! a path sent by an allowed kind arrives whole and names its sender's node; a kind the
//! configuration does not list is refused before it opens anything; a second sender is
//! refused the one slot; nothing is left in /dev/shm.
use kmpc_bus::messages::REFERENCE_PATH_POINTS;
use kmpc_bus::services::remove_shared_memory;
use kmpc_bus::{Bus, BusConfig, BusError, PathSender};

fn shm_files(prefix: &str) -> usize {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
                .count()
        })
        .unwrap_or(0)
}

#[test]
fn a_path_from_an_allowed_kind_arrives_a_foreign_kind_and_a_second_sender_are_refused() {
    let prefix = format!("kmpcrefpath{}_", std::process::id());
    let root = std::env::temp_dir().join(format!("{prefix}root"));
    let settings = BusConfig {
        robot: "r".into(),
        iceoryx_prefix: prefix.clone(),
        root_path: Some(root.clone()),
        ..BusConfig::default()
    };
    {
        let daemon = Bus::new(&settings, &settings.daemon_node_name()).unwrap();
        let paths = daemon.reference_path_receiver().unwrap();

        // a kind that `reference_senders` does not list never gets on the bus
        let e = PathSender::new(&settings, "intruder").err().unwrap();
        assert!(matches!(e, BusError::ReferenceKindRefused { .. }), "{e}");
        assert!(e.to_string().contains("kmpc-reference, kmpc-ros2"), "{e}");

        let mut sender = PathSender::new(&settings, "kmpc-reference").unwrap();
        assert_eq!(sender.subscribers(), 1);
        let points: Vec<[f64; 3]> = (0..REFERENCE_PATH_POINTS)
            .map(|i| [i as f64 * 0.1, i as f64, -(i as f64)])
            .collect();
        assert_eq!(sender.send(42, &points[..3]).unwrap(), 0);
        assert_eq!(sender.send(43, &points).unwrap(), 1);
        let too_long = vec![[0.0; 3]; REFERENCE_PATH_POINTS + 1];
        assert!(matches!(
            sender.send(44, &too_long),
            Err(BusError::PathTooLong { .. })
        ));

        let (first, publisher) = paths.receive_from().unwrap().unwrap();
        assert_eq!((first.stamp_ns, first.sequence), (42, 0));
        assert_eq!(first.to_points().unwrap(), points[..3]);
        let owner = paths.owner_of(publisher).unwrap();
        assert_eq!(owner.name, "kmpc-reference/r");
        assert!(settings.allows_reference_node(&owner.name));
        let (second, _) = paths.receive_from().unwrap().unwrap();
        assert_eq!(second.sequence, 1);
        assert_eq!(second.to_points().unwrap(), points);
        assert!(
            paths.receive().unwrap().is_none(),
            "the refused path was not sent"
        );

        // the slot is taken: a second sender (here of the other allowed kind) is refused,
        // naming the holder
        let e = PathSender::new(&settings, "kmpc-ros2").err().unwrap();
        assert!(matches!(e, BusError::PublisherTaken { .. }), "{e}");
        assert!(e.to_string().contains("kmpc-reference/r"), "{e}");

        // a sample sent just before its sender goes is still received
        sender.send(45, &points[..2]).unwrap();
        drop(sender);
        let (last, _) = paths.receive_from().unwrap().unwrap();
        assert_eq!(last.sequence, 2);
    }
    {
        // without a daemon, nobody subscribes: the path is not sent into the void
        let mut sender = PathSender::new(&settings, "kmpc-ros2").unwrap();
        assert!(matches!(
            sender.send(0, &[[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]]),
            Err(BusError::NoSubscriber { .. })
        ));
    }
    remove_shared_memory(&prefix);
    let _ = std::fs::remove_dir_all(&root);
    assert_eq!(shm_files(&prefix), 0, "/dev/shm/{prefix}* left behind");
}
