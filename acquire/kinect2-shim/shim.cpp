// pcs's Kinect v2 shim: the C interface of shim.h over libfreenect2's C++
// API. Built by acquire's build.rs (cc crate) only with the `kinect2`
// feature, against the libfreenect2 pkg-config finds (`freenect2`).
//
// What it is for: the few libfreenect2 calls acquire needs (enumerate, open
// with a pipeline, wait for a synchronised frame, register it; or, on the
// pcs pipeline, hand out the raw packets, JPEGs and device tables), behind
// plain C types so the Rust side needs no C++ knowledge. What it is not: no
// conversion to pcs's frame format, no retry policy (acquire's
// `--reconnect` reopens), no threads of its own (libfreenect2 runs its USB
// and decoding threads).

#include "shim.h"

#include <libfreenect2/config.h>
#include <libfreenect2/frame_listener_impl.h>
#include <libfreenect2/libfreenect2.hpp>
#include <libfreenect2/logger.h>
#include <libfreenect2/packet_pipeline.h>
#include <libfreenect2/registration.h>

#include <cstdio>
#include <cstring>
#include <exception>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace {

void put(char *out, size_t len, const std::string &text) {
    if (out == nullptr || len == 0) return;
    std::snprintf(out, len, "%s", text.c_str());
}

// libfreenect2 logs at Info by default (a dozen lines per open); pcs shows
// its warnings and errors on stderr, prefixed, and keeps the last one so a
// timeout can say what the library saw (an OpenCL failure, a USB error).
class CapturingLogger : public libfreenect2::Logger {
  public:
    CapturingLogger() { level_ = Warning; }
    void log(Level level, const std::string &message) override {
        // The library's macros do not all check level() first.
        if (level > level_) return;
        std::fprintf(stderr, "libfreenect2 %s: %s\n", level2str(level).c_str(), message.c_str());
        std::lock_guard<std::mutex> lock(mutex_);
        last_ = message;
    }
    std::string last() {
        std::lock_guard<std::mutex> lock(mutex_);
        return last_;
    }

  private:
    std::mutex mutex_;
    std::string last_;
};

CapturingLogger *logger() {
    // Never freed: libfreenect2 holds the pointer for the process's life.
    static CapturingLogger *instance = [] {
        auto *l = new CapturingLogger();
        libfreenect2::setGlobalLogger(l);
        return l;
    }();
    return instance;
}

std::string pipelines_built_text() {
    std::string text = "cpu";
#ifdef LIBFREENECT2_WITH_OPENGL_SUPPORT
    text += ", gl";
#endif
#ifdef LIBFREENECT2_WITH_OPENCL_SUPPORT
    text += ", cl";
#endif
#ifdef LIBFREENECT2_WITH_CUDA_SUPPORT
    text += ", cuda";
#endif
    return text;
}

const char *pipeline_name(int pipeline) {
    switch (pipeline) {
    case PCS_K2_PIPELINE_CPU: return "cpu";
    case PCS_K2_PIPELINE_GL: return "gl";
    case PCS_K2_PIPELINE_CL: return "cl";
    case PCS_K2_PIPELINE_CUDA: return "cuda";
    case PCS_K2_PIPELINE_PCS: return "pcs";
    default: return "?";
    }
}

// A new pipeline (owned by whoever opens a device with it), or null when
// libfreenect2 was built without it.
libfreenect2::PacketPipeline *make_pipeline(int pipeline) {
    switch (pipeline) {
    case PCS_K2_PIPELINE_CPU: return new libfreenect2::CpuPacketPipeline();
    case PCS_K2_PIPELINE_PCS: return new libfreenect2::DumpPacketPipeline();
#ifdef LIBFREENECT2_WITH_OPENGL_SUPPORT
    case PCS_K2_PIPELINE_GL: return new libfreenect2::OpenGLPacketPipeline();
#endif
#ifdef LIBFREENECT2_WITH_OPENCL_SUPPORT
    case PCS_K2_PIPELINE_CL: return new libfreenect2::OpenCLPacketPipeline();
#endif
#ifdef LIBFREENECT2_WITH_CUDA_SUPPORT
    case PCS_K2_PIPELINE_CUDA: return new libfreenect2::CudaPacketPipeline();
#endif
    default: return nullptr;
    }
}

std::string joined_serials(libfreenect2::Freenect2 &context, int count) {
    std::string text;
    for (int i = 0; i < count; ++i) {
        if (i > 0) text += ", ";
        text += context.getDeviceSerialNumber(i);
    }
    return text;
}

} // namespace

struct pcs_k2_device {
    // Declared first so it is destroyed last: the device needs its context.
    std::unique_ptr<libfreenect2::Freenect2> context;
    libfreenect2::Freenect2Device *device = nullptr;
    std::unique_ptr<libfreenect2::SyncMultiFrameListener> listener;
    std::unique_ptr<libfreenect2::Registration> registration;
    // On PCS_K2_PIPELINE_PCS, the device's pipeline (owned by the device).
    libfreenect2::DumpPacketPipeline *dump = nullptr;
    pcs_k2_camera_params params{};
    pcs_k2_device_info info{};
    pcs_k2_intrinsics intrinsics{};
    bool started = false;

    ~pcs_k2_device() {
        if (device != nullptr) {
            if (started) device->stop();
            device->close();
            delete device;
        }
    }
};

extern "C" uint32_t pcs_k2_pipelines_built(void) {
    uint32_t bits = (1u << PCS_K2_PIPELINE_CPU) | (1u << PCS_K2_PIPELINE_PCS);
#ifdef LIBFREENECT2_WITH_OPENGL_SUPPORT
    bits |= 1u << PCS_K2_PIPELINE_GL;
#endif
#ifdef LIBFREENECT2_WITH_OPENCL_SUPPORT
    bits |= 1u << PCS_K2_PIPELINE_CL;
#endif
#ifdef LIBFREENECT2_WITH_CUDA_SUPPORT
    bits |= 1u << PCS_K2_PIPELINE_CUDA;
#endif
    return bits;
}

extern "C" int pcs_k2_list(pcs_k2_device_info *out, int capacity, char *err, size_t err_len) {
    try {
        logger();
        libfreenect2::Freenect2 context;
        int count = context.enumerateDevices();
        for (int i = 0; i < count && i < capacity; ++i) {
            pcs_k2_device_info &info = out[i];
            std::memset(&info, 0, sizeof info);
            put(info.serial, sizeof info.serial, context.getDeviceSerialNumber(i));
        }
        return count;
    } catch (const std::exception &e) {
        put(err, err_len, std::string("libfreenect2: ") + e.what());
    } catch (...) {
        put(err, err_len, "libfreenect2: unknown C++ exception while listing devices");
    }
    return -1;
}

extern "C" pcs_k2_device *pcs_k2_open(const char *serial, int pipeline, float max_depth_m,
                                      float colour_exposure_ms, char *err, size_t err_len) {
    try {
        logger();
        const std::string wanted = serial != nullptr ? serial : "";
        // Checked before any USB work, so a build without the pipeline says
        // so whether or not a device is plugged in.
        if ((pcs_k2_pipelines_built() & (1u << pipeline)) == 0) {
            put(err, err_len,
                std::string("--pipeline ") + pipeline_name(pipeline) +
                    ": libfreenect2 was built without it (this one has: " +
                    pipelines_built_text() + ")");
            return nullptr;
        }
        auto k2 = std::make_unique<pcs_k2_device>();
        k2->context = std::make_unique<libfreenect2::Freenect2>();
        int count = k2->context->enumerateDevices();
        if (count <= 0) {
            // The caller names the serial it asked for.
            put(err, err_len, "no Kinect v2 connected (libfreenect2 sees none on USB)");
            return nullptr;
        }
        if (!wanted.empty()) {
            bool found = false;
            for (int i = 0; i < count; ++i) found |= k2->context->getDeviceSerialNumber(i) == wanted;
            if (!found) {
                put(err, err_len,
                    "no Kinect v2 with serial " + wanted + " (connected: " +
                        joined_serials(*k2->context, count) + ")");
                return nullptr;
            }
        }
        libfreenect2::PacketPipeline *p = make_pipeline(pipeline);
        if (pipeline == PCS_K2_PIPELINE_PCS)
            k2->dump = static_cast<libfreenect2::DumpPacketPipeline *>(p);
        // openDevice owns (and frees) the pipeline whatever it returns.
        k2->device = wanted.empty() ? k2->context->openDefaultDevice(p)
                                    : k2->context->openDevice(wanted, p);
        if (k2->device == nullptr) {
            std::string said = logger()->last();
            put(err, err_len,
                "cannot open the Kinect v2" + (wanted.empty() ? "" : " with serial " + wanted) +
                    (said.empty() ? std::string() : " (libfreenect2: " + said + ")"));
            return nullptr;
        }
        libfreenect2::Freenect2Device::Config config;
        config.MaxDepth = max_depth_m;
        k2->device->setConfiguration(config);
        k2->listener = std::make_unique<libfreenect2::SyncMultiFrameListener>(
            libfreenect2::Frame::Color | libfreenect2::Frame::Depth);
        k2->device->setColorFrameListener(k2->listener.get());
        k2->device->setIrAndDepthFrameListener(k2->listener.get());
        if (!k2->device->start()) {
            std::string said = logger()->last();
            put(err, err_len,
                "the Kinect v2 " + k2->device->getSerialNumber() + " does not start streaming" +
                    (said.empty() ? std::string() : " (libfreenect2: " + said + ")"));
            return nullptr;
        }
        k2->started = true;
        // A command on the device's control channel, sent once it runs.
        if (colour_exposure_ms > 0) k2->device->setColorSemiAutoExposure(colour_exposure_ms);
        // The factory parameters are read from the device during start.
        libfreenect2::Freenect2Device::IrCameraParams ir = k2->device->getIrCameraParams();
        libfreenect2::Freenect2Device::ColorCameraParams colour =
            k2->device->getColorCameraParams();
        // pcs registers the raw pipeline's frames itself.
        if (k2->dump == nullptr)
            k2->registration = std::make_unique<libfreenect2::Registration>(ir, colour);
        const float ir_fields[9] = {ir.fx, ir.fy, ir.cx, ir.cy, ir.k1, ir.k2, ir.k3, ir.p1, ir.p2};
        const float colour_fields[26] = {
            colour.fx,      colour.fy,      colour.cx,      colour.cy,      colour.shift_d,
            colour.shift_m, colour.mx_x3y0, colour.mx_x0y3, colour.mx_x2y1, colour.mx_x1y2,
            colour.mx_x2y0, colour.mx_x0y2, colour.mx_x1y1, colour.mx_x1y0, colour.mx_x0y1,
            colour.mx_x0y0, colour.my_x3y0, colour.my_x0y3, colour.my_x2y1, colour.my_x1y2,
            colour.my_x2y0, colour.my_x0y2, colour.my_x1y1, colour.my_x1y0, colour.my_x0y1,
            colour.my_x0y0};
        std::memcpy(k2->params.ir, ir_fields, sizeof ir_fields);
        std::memcpy(k2->params.colour, colour_fields, sizeof colour_fields);
        put(k2->info.serial, sizeof k2->info.serial, k2->device->getSerialNumber());
        put(k2->info.firmware, sizeof k2->info.firmware, k2->device->getFirmwareVersion());
        k2->intrinsics = pcs_k2_intrinsics{ir.fx, ir.fy, ir.cx, ir.cy};
        return k2.release();
    } catch (const std::exception &e) {
        put(err, err_len, std::string("libfreenect2: ") + e.what());
    } catch (...) {
        put(err, err_len, "libfreenect2: unknown C++ exception while opening the device");
    }
    return nullptr;
}

extern "C" void pcs_k2_describe(const pcs_k2_device *device, pcs_k2_device_info *info,
                                pcs_k2_intrinsics *intrinsics) {
    if (info != nullptr) *info = device->info;
    if (intrinsics != nullptr) *intrinsics = device->intrinsics;
}

extern "C" int pcs_k2_read(pcs_k2_device *device, int timeout_ms, float *depth_mm,
                           uint32_t *bgrx, uint32_t *device_timestamp, uint32_t *sequence,
                           char *err, size_t err_len) {
    if (device->registration == nullptr) {
        put(err, err_len, "pcs_k2_read on the pcs pipeline: read raw frames with pcs_k2_read_raw");
        return -1;
    }
    try {
        libfreenect2::FrameMap frames;
        if (!device->listener->waitForNewFrame(frames, timeout_ms)) return 1;
        libfreenect2::Frame *colour = frames[libfreenect2::Frame::Color];
        libfreenect2::Frame *depth = frames[libfreenect2::Frame::Depth];
        if (colour == nullptr || depth == nullptr || depth->width != PCS_K2_WIDTH ||
            depth->height != PCS_K2_HEIGHT) {
            device->listener->release(frames);
            put(err, err_len, "libfreenect2 delivered an incomplete or odd-sized frame");
            return -1;
        }
        // Written straight into the caller's buffers (the Frames do not own them).
        libfreenect2::Frame undistorted(PCS_K2_WIDTH, PCS_K2_HEIGHT, 4,
                                        reinterpret_cast<unsigned char *>(depth_mm));
        libfreenect2::Frame registered(PCS_K2_WIDTH, PCS_K2_HEIGHT, 4,
                                       reinterpret_cast<unsigned char *>(bgrx));
        device->registration->apply(colour, depth, &undistorted, &registered);
        // Registration copies colour pixels as they are; a decoder that
        // gives RGBX (Tegra) is swapped to the BGRX the interface promises.
        if (colour->format == libfreenect2::Frame::RGBX) {
            for (size_t i = 0; i < PCS_K2_WIDTH * PCS_K2_HEIGHT; ++i) {
                uint32_t v = bgrx[i];
                bgrx[i] = (v & 0xff00ff00u) | ((v & 0xffu) << 16) | ((v >> 16) & 0xffu);
            }
        }
        *device_timestamp = depth->timestamp;
        *sequence = depth->sequence;
        device->listener->release(frames);
        return 0;
    } catch (const std::exception &e) {
        put(err, err_len, std::string("libfreenect2: ") + e.what());
    } catch (...) {
        put(err, err_len, "libfreenect2: unknown C++ exception while reading a frame");
    }
    return -1;
}

extern "C" void pcs_k2_camera_params_of(const pcs_k2_device *device,
                                        pcs_k2_camera_params *params) {
    *params = device->params;
}

extern "C" int pcs_k2_raw_tables(const pcs_k2_device *device, uint8_t *p0, size_t p0_capacity,
                                 size_t *p0_len, float *x_table, float *z_table, int16_t *lut,
                                 char *err, size_t err_len) {
    if (device->dump == nullptr) {
        put(err, err_len, "the device tables are only handed out on the pcs pipeline");
        return -1;
    }
    try {
        size_t len = 0, x_len = 0, z_len = 0, lut_len = 0;
        const unsigned char *p0_data = device->dump->getDepthP0Tables(&len);
        const float *x = device->dump->getDepthXTable(&x_len);
        const float *z = device->dump->getDepthZTable(&z_len);
        const short *l = device->dump->getDepthLookupTable(&lut_len);
        const size_t pixels = PCS_K2_WIDTH * PCS_K2_HEIGHT;
        if (p0_data == nullptr || x == nullptr || z == nullptr || l == nullptr) {
            put(err, err_len, "libfreenect2 has not loaded the device tables (device not started?)");
            return -1;
        }
        if (len > p0_capacity || x_len != pixels || z_len != pixels ||
            lut_len != PCS_K2_LUT_ENTRIES) {
            put(err, err_len,
                "libfreenect2's device tables have unexpected sizes: P0 " + std::to_string(len) +
                    " bytes (room for " + std::to_string(p0_capacity) + "), x " +
                    std::to_string(x_len) + ", z " + std::to_string(z_len) + ", lookup " +
                    std::to_string(lut_len) + " entries");
            return -1;
        }
        std::memcpy(p0, p0_data, len);
        std::memcpy(x_table, x, pixels * sizeof(float));
        std::memcpy(z_table, z, pixels * sizeof(float));
        std::memcpy(lut, l, PCS_K2_LUT_ENTRIES * sizeof(short));
        *p0_len = len;
        return 0;
    } catch (const std::exception &e) {
        put(err, err_len, std::string("libfreenect2: ") + e.what());
    } catch (...) {
        put(err, err_len, "libfreenect2: unknown C++ exception while reading the device tables");
    }
    return -1;
}

extern "C" int pcs_k2_read_raw(pcs_k2_device *device, int timeout_ms, uint8_t *packet,
                               uint8_t *jpeg, size_t jpeg_capacity, size_t *jpeg_len,
                               pcs_k2_raw_info *info, char *err, size_t err_len) {
    if (device->dump == nullptr) {
        put(err, err_len, "pcs_k2_read_raw is only for the pcs pipeline");
        return -1;
    }
    try {
        libfreenect2::FrameMap frames;
        if (!device->listener->waitForNewFrame(frames, timeout_ms)) return 1;
        libfreenect2::Frame *colour = frames[libfreenect2::Frame::Color];
        libfreenect2::Frame *depth = frames[libfreenect2::Frame::Depth];
        // DumpPacketPipeline's frames are 1 × 1 with bytes_per_pixel the
        // length of the packet or JPEG.
        std::string wrong;
        if (colour == nullptr || depth == nullptr || colour->format != libfreenect2::Frame::Raw ||
            depth->format != libfreenect2::Frame::Raw) {
            wrong = "libfreenect2 delivered an incomplete frame or one that is not raw";
        } else if (depth->bytes_per_pixel != PCS_K2_DEPTH_PACKET_BYTES) {
            wrong = "a raw depth packet of " + std::to_string(depth->bytes_per_pixel) +
                    " bytes, expected " + std::to_string(PCS_K2_DEPTH_PACKET_BYTES);
        } else if (colour->bytes_per_pixel > jpeg_capacity) {
            wrong = "a colour JPEG of " + std::to_string(colour->bytes_per_pixel) +
                    " bytes, more than the " + std::to_string(jpeg_capacity) + " expected";
        }
        if (!wrong.empty()) {
            device->listener->release(frames);
            put(err, err_len, wrong);
            return -1;
        }
        std::memcpy(packet, depth->data, PCS_K2_DEPTH_PACKET_BYTES);
        std::memcpy(jpeg, colour->data, colour->bytes_per_pixel);
        *jpeg_len = colour->bytes_per_pixel;
        info->depth_timestamp = depth->timestamp;
        info->depth_sequence = depth->sequence;
        info->colour_timestamp = colour->timestamp;
        info->colour_sequence = colour->sequence;
        info->exposure = colour->exposure;
        info->gain = colour->gain;
        info->gamma = colour->gamma;
        device->listener->release(frames);
        return 0;
    } catch (const std::exception &e) {
        put(err, err_len, std::string("libfreenect2: ") + e.what());
    } catch (...) {
        put(err, err_len, "libfreenect2: unknown C++ exception while reading a raw frame");
    }
    return -1;
}

extern "C" void pcs_k2_last_log(char *out, size_t out_len) { put(out, out_len, logger()->last()); }

extern "C" void pcs_k2_close(pcs_k2_device *device) {
    try {
        delete device;
    } catch (...) {
        // Closing an unplugged device may throw; nothing is left to do.
    }
}
