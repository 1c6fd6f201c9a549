// libfreenect2's colour path on a JPEG and depth pcs hands it, for `pcs
// bench --kinect2-decode`: its TurboJPEG colour processor (the one its CPU
// pipeline uses) and Registration::apply, timed against pcs's own colour
// decoder and registration (pcs-kinect2-decode) in the same run; and
// TurboJPEG itself decoding the same JPEG at a DCT-scaled size (the sizes
// pcs decodes at), which libfreenect2 never asks for. Built by
// acquire's build.rs with the `kinect2` feature; its Rust side is
// src/kinect2/colour_timing.rs.
//
// The colour processor's class is declared only in libfreenect2's internal
// headers, as the CPU depth processor's (cpu_depth.cpp): without
// $LIBFREENECT2_SRC every function here fails saying so.

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

namespace {
void put_colour_error(char *out, size_t len, const std::string &text) {
    if (out == nullptr || len == 0) return;
    std::snprintf(out, len, "%s", text.c_str());
}
} // namespace

extern "C" {
struct pcs_k2_colour_timing;
pcs_k2_colour_timing *pcs_k2_colour_timing_new(const float *ir, const float *colour, char *err,
                                               size_t err_len);
int64_t pcs_k2_colour_timing_decode(pcs_k2_colour_timing *t, const uint8_t *jpeg, size_t len,
                                    char *err, size_t err_len);
int64_t pcs_k2_colour_timing_register(pcs_k2_colour_timing *t, const float *depth_mm, char *err,
                                      size_t err_len);
int64_t pcs_k2_colour_timing_turbojpeg(pcs_k2_colour_timing *t, const uint8_t *jpeg, size_t len,
                                       int width, int height, char *err, size_t err_len);
void pcs_k2_colour_timing_free(pcs_k2_colour_timing *t);
}

#ifdef PCS_K2_INTERNAL_HEADERS

#include <libfreenect2/frame_listener.hpp>
#include <libfreenect2/libfreenect2.hpp>
#include <libfreenect2/packet_pipeline.h>
#include <libfreenect2/registration.h>
// From $LIBFREENECT2_SRC/include/internal.
#include <libfreenect2/rgb_packet_processor.h>
#include <turbojpeg.h>

#include <algorithm>
#include <chrono>
#include <exception>
#include <memory>
#include <vector>

namespace {
// Keeps a pointer to the last colour frame; the processor keeps the frame
// itself (onNewFrame returns false) and reuses it for the next JPEG.
class LastFrame : public libfreenect2::FrameListener {
  public:
    libfreenect2::Frame *frame = nullptr;
    bool onNewFrame(libfreenect2::Frame::Type, libfreenect2::Frame *f) override {
        frame = f;
        return false;
    }
};
} // namespace

struct pcs_k2_colour_timing {
    libfreenect2::CpuPacketPipeline pipeline;
    LastFrame last;
    std::unique_ptr<libfreenect2::Registration> registration;
    libfreenect2::Frame depth{512, 424, 4};
    libfreenect2::Frame undistorted{512, 424, 4};
    libfreenect2::Frame registered{512, 424, 4};
    // TurboJPEG called directly, for the scaled decodes.
    tjhandle turbo = nullptr;
    std::vector<unsigned char> scaled = std::vector<unsigned char>(1920 * 1080 * 4);
    pcs_k2_colour_timing() = default;
    pcs_k2_colour_timing(const pcs_k2_colour_timing &) = delete;
    pcs_k2_colour_timing &operator=(const pcs_k2_colour_timing &) = delete;
    ~pcs_k2_colour_timing() {
        if (turbo != nullptr) tjDestroy(turbo);
    }
};

// `ir`: fx, fy, cx, cy, k1, k2, k3, p1, p2; `colour`: the 26 fields of
// ColorCameraParams in declaration order.
pcs_k2_colour_timing *pcs_k2_colour_timing_new(const float *ir, const float *colour, char *err,
                                               size_t err_len) {
    try {
        std::unique_ptr<pcs_k2_colour_timing> t(new pcs_k2_colour_timing());
        libfreenect2::Freenect2Device::IrCameraParams i;
        i.fx = ir[0], i.fy = ir[1], i.cx = ir[2], i.cy = ir[3];
        i.k1 = ir[4], i.k2 = ir[5], i.k3 = ir[6], i.p1 = ir[7], i.p2 = ir[8];
        libfreenect2::Freenect2Device::ColorCameraParams c;
        float *fields[26] = {&c.fx,      &c.fy,      &c.cx,      &c.cy,      &c.shift_d,
                             &c.shift_m, &c.mx_x3y0, &c.mx_x0y3, &c.mx_x2y1, &c.mx_x1y2,
                             &c.mx_x2y0, &c.mx_x0y2, &c.mx_x1y1, &c.mx_x1y0, &c.mx_x0y1,
                             &c.mx_x0y0, &c.my_x3y0, &c.my_x0y3, &c.my_x2y1, &c.my_x1y2,
                             &c.my_x2y0, &c.my_x0y2, &c.my_x1y1, &c.my_x1y0, &c.my_x0y1,
                             &c.my_x0y0};
        for (int n = 0; n < 26; n++) *fields[n] = colour[n];
        t->registration.reset(new libfreenect2::Registration(i, c));
        t->pipeline.getRgbPacketProcessor()->setFrameListener(&t->last);
        t->turbo = tjInitDecompress();
        if (t->turbo == nullptr) {
            put_colour_error(err, err_len,
                             std::string("TurboJPEG: tjInitDecompress: ") + tjGetErrorStr());
            return nullptr;
        }
        return t.release();
    } catch (const std::exception &e) {
        put_colour_error(err, err_len, std::string("libfreenect2 colour path: ") + e.what());
        return nullptr;
    }
}

int64_t pcs_k2_colour_timing_decode(pcs_k2_colour_timing *t, const uint8_t *jpeg, size_t len,
                                    char *err, size_t err_len) {
    try {
        libfreenect2::RgbPacket p{};
        // The processor reads the JPEG only.
        p.jpeg_buffer = const_cast<unsigned char *>(jpeg);
        p.jpeg_buffer_length = len;
        t->last.frame = nullptr;
        const auto start = std::chrono::steady_clock::now();
        t->pipeline.getRgbPacketProcessor()->process(p);
        const auto took = std::chrono::steady_clock::now() - start;
        if (t->last.frame == nullptr) {
            put_colour_error(err, err_len,
                             "libfreenect2's colour processor did not decode the JPEG");
            return -1;
        }
        return int64_t(std::chrono::duration_cast<std::chrono::nanoseconds>(took).count());
    } catch (const std::exception &e) {
        put_colour_error(err, err_len, std::string("libfreenect2 colour processor: ") + e.what());
        return -1;
    }
}

int64_t pcs_k2_colour_timing_register(pcs_k2_colour_timing *t, const float *depth_mm, char *err,
                                      size_t err_len) {
    if (t->last.frame == nullptr) {
        put_colour_error(err, err_len, "no colour frame decoded yet to register");
        return -1;
    }
    std::copy(depth_mm, depth_mm + 512 * 424, reinterpret_cast<float *>(t->depth.data));
    const auto start = std::chrono::steady_clock::now();
    t->registration->apply(t->last.frame, &t->depth, &t->undistorted, &t->registered);
    const auto took = std::chrono::steady_clock::now() - start;
    return int64_t(std::chrono::duration_cast<std::chrono::nanoseconds>(took).count());
}

// Flags 0 and BGRX, as libfreenect2's colour processor calls it; TurboJPEG
// picks the DCT scaling factor that gives `width` × `height` (1/2: 960 ×
// 540, 1/4: 480 × 270).
int64_t pcs_k2_colour_timing_turbojpeg(pcs_k2_colour_timing *t, const uint8_t *jpeg, size_t len,
                                       int width, int height, char *err, size_t err_len) {
    if (width <= 0 || height <= 0 || width > 1920 || height > 1080) {
        put_colour_error(err, err_len,
                         "TurboJPEG scaled decode: " + std::to_string(width) + " x " +
                             std::to_string(height) + " is not within 1920 x 1080");
        return -1;
    }
    const auto start = std::chrono::steady_clock::now();
    const int failed = tjDecompress2(t->turbo, jpeg, static_cast<unsigned long>(len),
                                     t->scaled.data(), width, 0, height, TJPF_BGRX, 0);
    const auto took = std::chrono::steady_clock::now() - start;
    if (failed != 0) {
        put_colour_error(err, err_len, std::string("TurboJPEG: tjDecompress2: ") + tjGetErrorStr());
        return -1;
    }
    return int64_t(std::chrono::duration_cast<std::chrono::nanoseconds>(took).count());
}

void pcs_k2_colour_timing_free(pcs_k2_colour_timing *t) { delete t; }

#else

struct pcs_k2_colour_timing {};

static const char *const COLOUR_NOT_BUILT =
    "libfreenect2's colour processor is not built into this binary: rebuild with "
    "LIBFREENECT2_SRC set to the libfreenect2 source tree (its internal headers declare "
    "the processor)";

pcs_k2_colour_timing *pcs_k2_colour_timing_new(const float *, const float *, char *err,
                                               size_t err_len) {
    put_colour_error(err, err_len, COLOUR_NOT_BUILT);
    return nullptr;
}

int64_t pcs_k2_colour_timing_decode(pcs_k2_colour_timing *, const uint8_t *, size_t, char *err,
                                    size_t err_len) {
    put_colour_error(err, err_len, COLOUR_NOT_BUILT);
    return -1;
}

int64_t pcs_k2_colour_timing_register(pcs_k2_colour_timing *, const float *, char *err,
                                      size_t err_len) {
    put_colour_error(err, err_len, COLOUR_NOT_BUILT);
    return -1;
}

int64_t pcs_k2_colour_timing_turbojpeg(pcs_k2_colour_timing *, const uint8_t *, size_t, int, int,
                                       char *err, size_t err_len) {
    put_colour_error(err, err_len, COLOUR_NOT_BUILT);
    return -1;
}

void pcs_k2_colour_timing_free(pcs_k2_colour_timing *t) { delete t; }

#endif
