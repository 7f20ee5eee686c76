use super::*;

/// A disk of `capacity` bytes that writes what fits and then fails with ENOSPC, as a file
/// system does.
struct SmallDisk {
    data: Vec<u8>,
    capacity: usize,
}

impl Sink for SmallDisk {
    fn append(&mut self, bytes: &[u8]) -> io::Result<()> {
        let room = self.capacity.saturating_sub(self.data.len());
        self.data.extend_from_slice(&bytes[..bytes.len().min(room)]);
        if bytes.len() > room {
            Err(io::Error::from_raw_os_error(28)) // ENOSPC
        } else {
            Ok(())
        }
    }
    fn truncate(&mut self, len: u64) -> io::Result<()> {
        self.data.truncate(len as usize);
        Ok(())
    }
    fn sync(&mut self) -> io::Result<()> {
        Ok(())
    }
}

fn line(out: &mut Vec<u8>, k: u32) {
    out.extend_from_slice(format!("{k},a whole line of the flight log\n").as_bytes());
}

fn whole_lines(data: &[u8]) -> Vec<u32> {
    let text = std::str::from_utf8(data).unwrap();
    assert!(text.is_empty() || text.ends_with('\n'), "torn: {text:?}");
    text.lines()
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

#[test]
fn a_full_disk_leaves_whole_lines_warns_once_and_writing_resumes() {
    let disk = SmallDisk {
        data: Vec::new(),
        capacity: 1000,
    };
    let mut log = RecordFile::new(disk, 0, 1.0, 0.0);
    let mut events = Vec::new();
    let n = 1300;
    let mut ended_at_s = None;
    for k in 0..n {
        let t = f64::from(k) * 0.01;
        match k {
            // Another file frees some space and takes it again: the flush at 4 s gets
            // through, those at 5 and 6 s do not; from 7 s on they all do.
            300 => log.sink.capacity = log.sink.data.len() + 10_000,
            420 => log.sink.capacity = log.sink.data.len(),
            620 => log.sink.capacity = 100_000,
            _ => {}
        }
        let event = log.append(t, |b| line(b, k));
        if let Some(Outage::Ended { .. }) = event {
            ended_at_s = Some(t);
        }
        events.extend(event);
        whole_lines(&log.sink.data);
    }
    events.extend(log.flush(f64::from(n) * 0.01));
    assert_eq!(events.len(), 2, "one warning per outage: {events:?}");
    assert_eq!(
        ended_at_s,
        Some(7.0 + RESUME_CONFIRM_S),
        "resumed after 5 s of good writes"
    );
    assert!(matches!(&events[0], Outage::Started(e) if e.raw_os_error() == Some(28)));
    let Outage::Ended { lost_records } = events[1] else {
        panic!("{events:?}")
    };
    // The file: the lines that fitted, then everything from the first write after the space
    // came back; the lost ones are exactly the ones counted.
    let kept = whole_lines(&log.sink.data);
    assert!(kept.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(kept.len() as u64 + lost_records, u64::from(n));
    assert_eq!(log.lost_records(), lost_records);
    assert_eq!(*kept.last().unwrap(), n - 1);
    let (last, lost) = log.close();
    assert!(last.is_none());
    assert_eq!(lost, lost_records);
}

#[test]
fn a_full_disk_at_shutdown_is_reported_not_an_error() {
    let disk = SmallDisk {
        data: b"header\n".to_vec(),
        capacity: 20,
    };
    let mut log = RecordFile::new(disk, 7, 1.0, 0.0);
    for k in 0..5 {
        assert!(log.append(0.1, |b| line(b, k)).is_none(), "buffered");
    }
    let (outage, lost) = log.close();
    assert!(matches!(outage, Some(Outage::Started(_))));
    assert_eq!(lost, 5);
}

#[test]
fn a_real_file_is_cut_back_to_the_last_whole_record() {
    let dir = std::env::temp_dir().join(format!("aadc-logfile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("log.csv");
    let mut file = AppendFile::create(&path).unwrap();
    file.append(b"one\ntw").unwrap();
    file.truncate(4).unwrap();
    file.append(b"three\n").unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "one\nthree\n");
    std::fs::remove_dir_all(&dir).unwrap();
}
