//! Files written whole or not at all: every output file (`--trace`,
//! `--plot`, `--junit`, tables) goes to a temporary file beside its target
//! and is moved into its place once whole (the old file removed just
//! before), so an interrupted run never leaves a truncated file.

use std::path::{Path, PathBuf};

/// A temporary path beside `path` (same folder, so the rename is atomic).
fn temporary(path: &Path) -> PathBuf {
    let name = path.file_name().map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Writes `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    with_temporary(path, |tmp| std::fs::write(tmp, bytes))
}

/// Lets `produce` write the file at a temporary path, then removes `path`
/// and renames the temporary to it (creating its folder if needed); on
/// error the temporary is removed and `path` left as it was.
pub fn with_temporary<E: From<std::io::Error>>(
    path: &Path,
    produce: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(E::from)?;
    }
    let tmp = temporary(path);
    match produce(&tmp) {
        // The old file goes first: renaming over a file makes ext4 (with
        // its default `auto_da_alloc`) write the new one out to disk at
        // once, about 5 ms for a 2 MB recording, a quarter of the run it
        // records. A removal that fails (no old file) leaves the rename to
        // report what is wrong.
        Ok(()) => {
            let _ = std::fs::remove_file(path);
            std::fs::rename(&tmp, path).map_err(|e| {
                let _ = std::fs::remove_file(&tmp);
                E::from(e)
            })
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_failed_write_leaves_the_old_file() {
        let dir = std::env::temp_dir().join(format!("vgrasp-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out.txt");
        super::write(&path, b"first").unwrap();
        let failed: Result<(), std::io::Error> = super::with_temporary(&path, |tmp| {
            std::fs::write(tmp, b"half")?;
            Err(std::io::Error::other("interrupted"))
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"first");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "the temporary was left behind");
        // A write that succeeds replaces the old file.
        super::write(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        // A target that is a folder is refused, and the folder kept.
        let folder = dir.join("folder");
        std::fs::create_dir(&folder).unwrap();
        assert!(super::write(&folder, b"x").is_err());
        assert!(folder.is_dir());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2, "the temporary was left behind");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
