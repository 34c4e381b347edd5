//! Where a log goes: the path must name a file (or nothing yet) whose parent is a directory
//! or can be made one ([`check_path`]); a file already at the path (the log of a daemon that
//! crashed and was restarted with the same configuration) is kept, renamed to
//! `<stem>.<n>.<ext>`, the first free `n` from 1 ([`keep_previous`]), and the later parts
//! of a split log ([`super::split`]) go with it, `<stem>.part-<k>.<ext>` to
//! `<stem>.<n>.part-<k>.<ext>`, so that the kept log is read whole from its first part. Only
//! files are kept this way: a directory at the path is refused, not moved aside.
use super::split::{part_number, part_path};
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// Checks that a log can be written at `path`: it is not a directory, and neither its parent
/// nor any ancestor that exists is anything but a directory. Nothing is created.
pub fn check_path(path: &Path) -> Result<()> {
    if path.is_dir() {
        bail!(
            "invalid `logging.path` = `{}`: a directory; allowed a file's name, such as `{}`",
            path.display(),
            path.join("run.mcap").display()
        );
    }
    for ancestor in path.ancestors().skip(1) {
        if ancestor.as_os_str().is_empty() {
            break;
        }
        match std::fs::metadata(ancestor) {
            Ok(m) if m.is_dir() => break,
            Ok(_) => bail!(
                "invalid `logging.path` = `{}`: its parent `{}` is a file, not a directory",
                path.display(),
                ancestor.display()
            ),
            Err(_) => continue,
        }
    }
    Ok(())
}

/// A file's stem and its extension with the dot (`run.mcap`: `run`, `.mcap`; `log`: `log`,
/// nothing).
pub fn stem_and_extension(path: &Path) -> (String, String) {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    (stem, ext)
}

/// Where the file already at `path` is kept: `<stem>.<n>.<ext>` (`<name>.<n>` without an
/// extension), the first free `n` from 1.
pub fn kept_path(path: &Path) -> PathBuf {
    let (stem, ext) = stem_and_extension(path);
    let mut n = 1u64;
    loop {
        let candidate = path.with_file_name(format!("{stem}.{n}{ext}"));
        if std::fs::symlink_metadata(&candidate).is_err() {
            return candidate;
        }
        n += 1;
    }
}

/// Checks the path ([`check_path`]), makes its parent directory, and renames a file already
/// at `path` to [`kept_path`], and its later parts beside it to the kept name's
/// (`keep_parts`); returns where it went.
pub fn keep_previous(path: &Path) -> Result<Option<PathBuf>> {
    check_path(path)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create `{}`", dir.display()))?;
    }
    if std::fs::symlink_metadata(path).is_err() {
        return Ok(None);
    }
    let kept = kept_path(path);
    std::fs::rename(path, &kept).with_context(|| {
        format!(
            "cannot keep the previous log `{}` as `{}`",
            path.display(),
            kept.display()
        )
    })?;
    keep_parts(path, &kept)?;
    Ok(Some(kept))
}

/// Renames the later parts of the split log whose first part was at `first` (files named
/// [`part_path`]`(first, k)`) to the parts of `kept`; a name already taken keeps the part
/// at its [`kept_path`].
fn keep_parts(first: &Path, kept: &Path) -> Result<()> {
    let dir = match first.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let Some(name) = first.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return Ok(());
    };
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let Some(k) = part_number(&name, &entry.file_name().to_string_lossy()) else {
            continue;
        };
        let from = part_path(first, k);
        let mut to = part_path(kept, k);
        if std::fs::symlink_metadata(&to).is_ok() {
            to = kept_path(&to);
        }
        std::fs::rename(&from, &to).with_context(|| {
            format!(
                "cannot keep the previous log's part `{}` as `{}`",
                from.display(),
                to.display()
            )
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_or_a_file_as_parent_is_refused_with_the_field_named() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().join("d");
        std::fs::create_dir(&d).unwrap();
        let e = format!("{:#}", keep_previous(&d).unwrap_err());
        assert_eq!(
            e,
            format!(
                "invalid `logging.path` = `{}`: a directory; allowed a file's name, such as `{}`",
                d.display(),
                d.join("run.mcap").display()
            )
        );
        assert!(d.is_dir(), "the directory is left where it is");
        let file = dir.path().join("afile");
        std::fs::write(&file, b"x").unwrap();
        for path in [file.join("run.mcap"), file.join("sub/run.mcap")] {
            let e = format!("{:#}", keep_previous(&path).unwrap_err());
            assert_eq!(
                e,
                format!(
                    "invalid `logging.path` = `{}`: its parent `{}` is a file, not a directory",
                    path.display(),
                    file.display()
                )
            );
        }
        // a new directory is made, a file at the path is kept
        let path = dir.path().join("new/run.mcap");
        assert_eq!(keep_previous(&path).unwrap(), None);
        std::fs::write(&path, b"old").unwrap();
        let kept = keep_previous(&path).unwrap().unwrap();
        assert_eq!(kept, dir.path().join("new/run.1.mcap"));
        assert_eq!(std::fs::read(&kept).unwrap(), b"old");
        // a split log's later parts go with its first; other files stay
        std::fs::write(&path, b"first").unwrap();
        std::fs::write(dir.path().join("new/run.part-2.mcap"), b"second").unwrap();
        std::fs::write(dir.path().join("new/run.part-2.1.mcap"), b"other").unwrap();
        let kept = keep_previous(&path).unwrap().unwrap();
        assert_eq!(kept, dir.path().join("new/run.2.mcap"));
        let part = dir.path().join("new/run.2.part-2.mcap");
        assert_eq!(std::fs::read(&part).unwrap(), b"second");
        assert!(!dir.path().join("new/run.part-2.mcap").exists());
        assert!(dir.path().join("new/run.part-2.1.mcap").exists());
        check_path(Path::new("relative.mcap")).unwrap();
    }
}
