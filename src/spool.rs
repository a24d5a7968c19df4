//! A file written by a thread of its own, so that the file system's work
//! runs beside the caller's encoding instead of after it.
//!
//! [`Spool`] gathers what is written into blocks and hands each full block
//! to its thread, which appends it to the file. It is [`Seek`]able the way
//! a chunked writer needs (the MCAP writer seeks back to a chunk's header
//! to write its length, then to the end): a write behind the blocks handed
//! over goes to the thread as a patch at that offset; a write inside the
//! block still held is made in memory. Seeking past the end is refused.
//!
//! On `scripts/pick_and_place.rhai` the file system's share of writing a
//! recording (page allocation, ext4's delayed allocation: about 2 ms a
//! megabyte on the 2-core machine) was a third of the recording's time.

use std::fs::File;
use std::io::{self, Seek, SeekFrom, Write};
use std::sync::mpsc::{channel, sync_channel, Receiver, SyncSender};
use std::thread::JoinHandle;

/// Bytes the spool gathers before handing them to its thread.
pub const BLOCK: usize = 128 * 1024;

/// What the thread is told to do, in order.
enum Op {
    /// Append these bytes at the end of the file.
    Append(Vec<u8>),
    /// Write these bytes at this offset (inside what was appended).
    Patch { at: u64, bytes: Vec<u8> },
}

/// A [`File`] written by a background thread. [`Spool::finish`] waits until
/// the file holds every byte and returns the thread's first error; once the
/// thread has failed, the next write that reaches it fails too.
pub struct Spool {
    /// The bytes from `block_at` on, not yet handed over.
    block: Vec<u8>,
    /// The file offset of `block[0]`.
    block_at: u64,
    /// Where the next write goes.
    pos: u64,
    to_thread: Option<SyncSender<Op>>,
    /// Blocks written out, emptied, to fill again: fresh blocks of this
    /// size are pages mapped anew, and their first touches cost more than
    /// the copy.
    written: Receiver<Vec<u8>>,
    thread: Option<JoinHandle<io::Result<()>>>,
}

impl Spool {
    /// Spools writes to `file` from where it stands (a new file: offset 0).
    /// Fails only if the thread cannot be started.
    pub fn new(mut file: File) -> io::Result<Self> {
        // A few blocks in flight at most: the spool never holds much more
        // than the file system is behind by.
        let (to_thread, ops) = sync_channel::<Op>(4);
        let (back, written) = channel();
        let thread = std::thread::Builder::new().name("vgrasp-spool".into()).spawn(move || {
            for op in ops {
                match op {
                    Op::Append(mut block) => {
                        file.write_all(&block)?;
                        block.clear();
                        // The spool may be gone already: then the block is freed.
                        let _ = back.send(block);
                    }
                    Op::Patch { at, bytes } => {
                        file.seek(SeekFrom::Start(at))?;
                        file.write_all(&bytes)?;
                        file.seek(SeekFrom::End(0))?;
                    }
                }
            }
            file.flush()
        })?;
        Ok(Spool {
            block: Vec::with_capacity(2 * BLOCK),
            block_at: 0,
            pos: 0,
            to_thread: Some(to_thread),
            written,
            thread: Some(thread),
        })
    }

    /// The file's length as written so far (handed over and held).
    fn len(&self) -> u64 {
        self.block_at + self.block.len() as u64
    }

    fn send(&mut self, op: Op) -> io::Result<()> {
        match self.to_thread.as_ref().is_some_and(|t| t.send(op).is_ok()) {
            true => Ok(()),
            // The thread has stopped: its error says why.
            false => Err(self.join().err().unwrap_or_else(|| io::Error::other("the file's writer has stopped"))),
        }
    }

    /// Hands the held block to the thread.
    fn hand_over(&mut self) -> io::Result<()> {
        if self.block.is_empty() {
            return Ok(());
        }
        let next = self.written.try_recv().unwrap_or_else(|_| Vec::with_capacity(2 * BLOCK));
        let block = std::mem::replace(&mut self.block, next);
        self.block_at += block.len() as u64;
        self.send(Op::Append(block))
    }

    /// Closes the channel and waits for the thread.
    fn join(&mut self) -> io::Result<()> {
        self.to_thread = None;
        match self.thread.take().map(|t| t.join()) {
            None | Some(Ok(Ok(()))) => Ok(()),
            Some(Ok(Err(e))) => Err(e),
            Some(Err(_)) => Err(io::Error::other("the file's writer panicked")),
        }
    }

    /// Writes what is held and waits until the file holds every byte.
    pub fn finish(mut self) -> io::Result<()> {
        self.hand_over()?;
        self.join()
    }
}

impl Write for Spool {
    /// Appending, the common case, is a copy into the held block; writes
    /// behind the end go through [`Spool::write_inside`].
    #[inline]
    fn write(&mut self, bytes: &[u8]) -> io::Result<usize> {
        if self.pos != self.len() {
            return self.write_inside(bytes);
        }
        self.block.extend_from_slice(bytes);
        self.pos += bytes.len() as u64;
        if self.block.len() >= BLOCK {
            self.hand_over()?;
        }
        Ok(bytes.len())
    }

    /// Hands the held bytes over; the thread writes them in its time.
    fn flush(&mut self) -> io::Result<()> {
        match self.pos == self.len() {
            true => self.hand_over(),
            false => Ok(()),
        }
    }
}

impl Spool {
    /// A write that starts behind the end: a patch of what was handed
    /// over, then over the held block's bytes, then past its end.
    fn write_inside(&mut self, bytes: &[u8]) -> io::Result<usize> {
        let mut rest = bytes;
        if self.pos < self.block_at {
            // Behind the held block: a patch of what was handed over.
            let k = rest.len().min((self.block_at - self.pos) as usize);
            self.send(Op::Patch { at: self.pos, bytes: rest[..k].to_vec() })?;
            self.pos += k as u64;
            rest = &rest[k..];
        }
        if !rest.is_empty() {
            // Over the held block's bytes, then past its end.
            let i = (self.pos - self.block_at) as usize;
            let over = rest.len().min(self.block.len() - i);
            self.block[i..i + over].copy_from_slice(&rest[..over]);
            self.block.extend_from_slice(&rest[over..]);
            self.pos += rest.len() as u64;
        }
        // Handed over only from the end, by the next append.
        Ok(bytes.len())
    }
}

impl Seek for Spool {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        let pos = match to {
            SeekFrom::Start(p) => Some(p),
            SeekFrom::End(d) => self.len().checked_add_signed(d),
            SeekFrom::Current(d) => self.pos.checked_add_signed(d),
        };
        match pos.filter(|&p| p <= self.len()) {
            Some(p) => {
                self.pos = p;
                Ok(p)
            }
            None => {
                Err(io::Error::new(io::ErrorKind::InvalidInput, "a spooled file seeks only within what is written"))
            }
        }
    }
}

impl Drop for Spool {
    fn drop(&mut self) {
        // An abandoned file (an error on the way): let the thread end.
        let _ = self.join();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use std::io::Cursor;

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("vgrasp-spool-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    /// Random appends, seeks back into handed-over and held bytes, patches
    /// across the boundary and seeks to the end leave the file holding what
    /// the same writes leave in a `Cursor`.
    #[test]
    fn a_spooled_file_holds_what_a_cursor_holds() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        for trial in 0..8 {
            let path = scratch(&format!("random_{trial}"));
            let mut spool = Spool::new(File::create(&path).unwrap()).unwrap();
            let mut cursor = Cursor::new(Vec::new());
            for _ in 0..400 {
                let len = cursor.get_ref().len() as u64;
                match rng.random_range(0..10) {
                    0 if len > 0 => {
                        let at = rng.random_range(0..len);
                        assert_eq!(spool.seek(SeekFrom::Start(at)).unwrap(), cursor.seek(SeekFrom::Start(at)).unwrap());
                    }
                    1 => {
                        assert_eq!(spool.seek(SeekFrom::End(0)).unwrap(), cursor.seek(SeekFrom::End(0)).unwrap());
                    }
                    2 => spool.flush().unwrap(),
                    _ => {
                        // Mostly small writes, sometimes more than a block.
                        let n = if rng.random_bool(0.05) {
                            rng.random_range(BLOCK..3 * BLOCK)
                        } else {
                            rng.random_range(1..5000)
                        };
                        let bytes: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                        spool.write_all(&bytes).unwrap();
                        cursor.write_all(&bytes).unwrap();
                    }
                }
                assert_eq!(spool.stream_position().unwrap(), cursor.position());
            }
            spool.finish().unwrap();
            let file = std::fs::read(&path).unwrap();
            assert_eq!(file.len(), cursor.get_ref().len(), "trial {trial}");
            assert!(file == *cursor.get_ref(), "trial {trial}: the bytes differ");
            let _ = std::fs::remove_file(&path);
        }
    }

    #[test]
    fn seeking_past_the_end_is_refused() {
        let path = scratch("past_end");
        let mut spool = Spool::new(File::create(&path).unwrap()).unwrap();
        spool.write_all(b"abc").unwrap();
        assert!(spool.seek(SeekFrom::Start(4)).is_err());
        assert!(spool.seek(SeekFrom::Current(-4)).is_err());
        assert_eq!(spool.seek(SeekFrom::End(-1)).unwrap(), 2);
        spool.write_all(b"Z").unwrap();
        spool.finish().unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"abZ");
        let _ = std::fs::remove_file(&path);
    }

    /// A file the thread cannot write (opened read-only) fails the writes
    /// that reach the thread, or `finish`, with the file system's error.
    #[test]
    fn the_threads_error_comes_back() {
        let path = scratch("read_only");
        std::fs::write(&path, b"").unwrap();
        let mut spool = Spool::new(File::open(&path).unwrap()).unwrap();
        let mut failed = false;
        for _ in 0..16 {
            if spool.write_all(&[7u8; BLOCK]).is_err() {
                failed = true;
                break;
            }
        }
        assert!(failed || spool.finish().is_err());
        let _ = std::fs::remove_file(&path);
    }
}
