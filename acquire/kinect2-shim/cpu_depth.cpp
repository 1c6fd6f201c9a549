// libfreenect2's CPU depth processor on packets and tables pcs hands it,
// for `pcs bench --kinect2-decode`: the reference pcs's own decoder
// (pcs-kinect2-decode) is timed against, in the same run. Part of the
// shim (shim.h); built by acquire's build.rs with the `kinect2` feature.
//
// The processor is reached through public API only: a CpuPacketPipeline's
// depth processor, whose virtual functions (loading the tables,
// process()) libfreenect2's internal headers declare; so this needs the
// source tree libfreenect2 was built from, in $LIBFREENECT2_SRC when
// acquire is built. Without it every function here fails saying so.

#include "shim.h"

#include <cstdio>
#include <string>

namespace {
void put_error(char *out, size_t len, const std::string &text) {
    if (out == nullptr || len == 0) return;
    std::snprintf(out, len, "%s", text.c_str());
}
} // namespace

#ifdef PCS_K2_INTERNAL_HEADERS

#include <libfreenect2/frame_listener.hpp>
#include <libfreenect2/libfreenect2.hpp>
#include <libfreenect2/packet_pipeline.h>
// From $LIBFREENECT2_SRC/include/internal.
#include <libfreenect2/depth_packet_processor.h>

#include <chrono>
#include <exception>
#include <vector>

namespace {
// Takes the frames and keeps nothing: only the processing is timed.
class Discard : public libfreenect2::FrameListener {
  public:
    bool onNewFrame(libfreenect2::Frame::Type, libfreenect2::Frame *) override { return false; }
};
} // namespace

struct pcs_k2_cpu_depth {
    libfreenect2::CpuPacketPipeline pipeline;
    Discard discard;
};

pcs_k2_cpu_depth *pcs_k2_cpu_depth_new(const uint8_t *p0_response, size_t p0_len,
                                       const float *x_table, const float *z_table,
                                       const int16_t *lut, float max_depth_m, char *err,
                                       size_t err_len) {
    try {
        pcs_k2_cpu_depth *d = new pcs_k2_cpu_depth();
        libfreenect2::DepthPacketProcessor *processor = d->pipeline.getDepthPacketProcessor();
        libfreenect2::Freenect2Device::Config config;
        config.MaxDepth = max_depth_m;
        processor->setFrameListener(&d->discard);
        processor->setConfiguration(config);
        // The processor takes a mutable buffer but only reads it.
        std::vector<unsigned char> p0(p0_response, p0_response + p0_len);
        processor->loadP0TablesFromCommandResponse(p0.data(), p0.size());
        processor->loadXZTables(x_table, z_table);
        processor->loadLookupTable(lut);
        return d;
    } catch (const std::exception &e) {
        put_error(err, err_len, std::string("libfreenect2 CPU depth processor: ") + e.what());
        return nullptr;
    }
}

int64_t pcs_k2_cpu_depth_process(pcs_k2_cpu_depth *d, const uint8_t *packet, size_t packet_len,
                                 char *err, size_t err_len) {
    try {
        libfreenect2::DepthPacket p{};
        // Read only, as above.
        p.buffer = const_cast<unsigned char *>(packet);
        p.buffer_length = packet_len;
        const auto start = std::chrono::steady_clock::now();
        d->pipeline.getDepthPacketProcessor()->process(p);
        const auto took = std::chrono::steady_clock::now() - start;
        return int64_t(std::chrono::duration_cast<std::chrono::nanoseconds>(took).count());
    } catch (const std::exception &e) {
        put_error(err, err_len, std::string("libfreenect2 CPU depth processor: ") + e.what());
        return -1;
    }
}

void pcs_k2_cpu_depth_free(pcs_k2_cpu_depth *d) { delete d; }

#else

struct pcs_k2_cpu_depth {};

static const char *const NOT_BUILT =
    "libfreenect2's CPU depth processor is not built into this binary: rebuild with "
    "LIBFREENECT2_SRC set to the libfreenect2 source tree (its internal headers declare "
    "the processor)";

pcs_k2_cpu_depth *pcs_k2_cpu_depth_new(const uint8_t *, size_t, const float *, const float *,
                                       const int16_t *, float, char *err, size_t err_len) {
    put_error(err, err_len, NOT_BUILT);
    return nullptr;
}

int64_t pcs_k2_cpu_depth_process(pcs_k2_cpu_depth *, const uint8_t *, size_t, char *err,
                                 size_t err_len) {
    put_error(err, err_len, NOT_BUILT);
    return -1;
}

void pcs_k2_cpu_depth_free(pcs_k2_cpu_depth *d) { delete d; }

#endif
