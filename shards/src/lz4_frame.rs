//! One-shot LZ4 frame decompression into a buffer of the known output size.
//!
//! MCAP chunks are LZ4 frames of linked blocks. The streaming decoder of the `lz4` crate feeds
//! liblz4 through a 32 KiB input buffer and, not knowing that its output stays put, lets
//! liblz4 copy every block into its own history buffer as well; decoding a whole frame into
//! its final place in one call (`stable_dst`) takes about two thirds of the time.

use anyhow::{bail, ensure};
use lz4_sys::{
    LZ4FDecompressOptions, LZ4FDecompressionContext, LZ4F_createDecompressionContext, LZ4F_decompress, LZ4F_freeDecompressionContext,
    LZ4F_isError, LZ4F_VERSION,
};

/// Decompress the LZ4 frame `src` into `dst`, which must be exactly its decompressed size.
/// With `content_checksum` false, the frame's own XXH32 checksum is neither computed nor
/// checked: for a caller that checks the output with a checksum of its own (an MCAP chunk's
/// CRC), computing both cost a quarter of a random read.
pub fn decompress_into(src: &[u8], dst: &mut [u8], content_checksum: bool) -> anyhow::Result<()> {
    let mut ctx = LZ4FDecompressionContext(std::ptr::null_mut());
    // SAFETY: the context is created here, used with in-bounds pointers and lengths only, and
    // freed on every path below.
    unsafe {
        ensure!(LZ4F_isError(LZ4F_createDecompressionContext(&mut ctx, LZ4F_VERSION)) == 0, "cannot create an LZ4 decompression context");
        // lz4-sys declares liblz4's options as `stableDst` and three reserved words; the first
        // of those is `skipChecksums` since liblz4 1.9.4 (lz4-sys 1.11 builds 1.10.0).
        let options = LZ4FDecompressOptions { stable_dst: 1, reserved: [u32::from(!content_checksum), 0, 0] };
        let (mut read, mut written) = (0usize, 0usize);
        let outcome = loop {
            let mut src_size = src.len() - read;
            let mut dst_size = dst.len() - written;
            let hint = LZ4F_decompress(ctx, dst.as_mut_ptr().add(written), &mut dst_size, src.as_ptr().add(read), &mut src_size, &options);
            if LZ4F_isError(hint) != 0 {
                break Err(anyhow::anyhow!("corrupt LZ4 chunk"));
            }
            read += src_size;
            written += dst_size;
            if hint == 0 {
                break Ok(()); // the frame is complete
            }
            if src_size == 0 && dst_size == 0 {
                break Err(anyhow::anyhow!("LZ4 chunk ends early or decompresses to more than {} bytes", dst.len()));
            }
        };
        LZ4F_freeDecompressionContext(ctx);
        outcome?;
        if written != dst.len() {
            bail!("LZ4 chunk decompressed to {written} bytes, its header says {}", dst.len());
        }
    }
    Ok(())
}
