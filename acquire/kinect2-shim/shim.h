/* The C interface of pcs's Kinect v2 shim (shim.cpp) over libfreenect2's
 * C++ API, for acquire's `kinect2` module (Rust FFI, acquire/src/kinect2_ffi.rs
 * mirrors every declaration here: change both together).
 *
 * What it is for: enumerate devices, open one with a chosen packet
 * pipeline, and hand out synchronised, registered 512×424 frames.
 * What it is not: no conversion to pcs's frame format (plain Rust,
 * acquire/src/kinect2_frames.rs), no threads of its own, no retry policy.
 *
 * Every function reports failure by its return value and writes a
 * NUL-terminated message into `err` (capacity `err_len`, may be 0). No C++
 * exception leaves the shim. */
#ifndef PCS_KINECT2_SHIM_H
#define PCS_KINECT2_SHIM_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Size of the depth, IR and registered images (the IR camera's). */
#define PCS_K2_WIDTH 512
#define PCS_K2_HEIGHT 424

/* Packet pipelines, as `--pipeline` names them. */
#define PCS_K2_PIPELINE_CPU 0
#define PCS_K2_PIPELINE_GL 1
#define PCS_K2_PIPELINE_CL 2
#define PCS_K2_PIPELINE_CUDA 3

/* Capacity of the strings of a device's description, NUL included. */
#define PCS_K2_TEXT 64

typedef struct pcs_k2_device_info {
    char serial[PCS_K2_TEXT];
    char firmware[PCS_K2_TEXT];
} pcs_k2_device_info;

/* The IR camera's intrinsics (pixels), those of the undistorted depth. */
typedef struct pcs_k2_intrinsics {
    float fx;
    float fy;
    float cx;
    float cy;
} pcs_k2_intrinsics;

typedef struct pcs_k2_device pcs_k2_device;

/* Bit (1 << PCS_K2_PIPELINE_x) set for each pipeline libfreenect2 was
 * built with (cpu always). */
uint32_t pcs_k2_pipelines_built(void);

/* Writes up to `capacity` devices to `out`; returns how many are
 * connected (may exceed capacity), or -1 on error. Serials only
 * (`firmware` left ""): reading the firmware needs libfreenect2's
 * openDevice, which resets the device's USB connection, and would break
 * the stream of another process using it. */
int pcs_k2_list(pcs_k2_device_info *out, int capacity, char *err, size_t err_len);

/* Opens the device with serial `serial` (NULL or "": the first one) on
 * `pipeline`, sets the depth range to [0.5 m, max_depth_m], starts colour
 * and depth. NULL on failure (no such device, pipeline not built, USB
 * error), with the reason in `err`. */
pcs_k2_device *pcs_k2_open(const char *serial, int pipeline, float max_depth_m,
                           char *err, size_t err_len);

/* Serial, firmware version and IR intrinsics of an open device. */
void pcs_k2_describe(const pcs_k2_device *device, pcs_k2_device_info *info,
                     pcs_k2_intrinsics *intrinsics);

/* Waits up to `timeout_ms` for a synchronised colour+depth frame and
 * registers it: `depth_mm` gets the undistorted depth (float mm, 0 = no
 * reading), `bgrx` the colour registered to it (4 bytes a pixel, B G R X),
 * both PCS_K2_WIDTH × PCS_K2_HEIGHT; `device_timestamp` the depth frame's
 * device time (units of 0.125 ms, wraps at 2^32). Returns 0 with a frame,
 * 1 on timeout, -1 on error. */
int pcs_k2_read(pcs_k2_device *device, int timeout_ms, float *depth_mm, uint32_t *bgrx,
                uint32_t *device_timestamp, uint32_t *sequence, char *err, size_t err_len);

/* The last error or warning libfreenect2 logged in this process ("" if
 * none), for messages after a timeout. */
void pcs_k2_last_log(char *out, size_t out_len);

/* Stops and closes the device; NULL is allowed. */
void pcs_k2_close(pcs_k2_device *device);

/* libfreenect2's CPU depth processor alone (cpu_depth.cpp), for timing
 * pcs's own decoder against it on the same packets. Needs libfreenect2's
 * source tree when acquire is built (LIBFREENECT2_SRC); without it
 * pcs_k2_cpu_depth_new fails saying so. */
typedef struct pcs_k2_cpu_depth pcs_k2_cpu_depth;

/* A processor with these tables (getDepthP0Tables' response, 512×424 x
 * and z tables, the 2048-entry lookup table) and depth up to
 * max_depth_m, both filters on. NULL on failure, the reason in `err`. */
pcs_k2_cpu_depth *pcs_k2_cpu_depth_new(const uint8_t *p0_response, size_t p0_len,
                                       const float *x_table, const float *z_table,
                                       const int16_t *lut, float max_depth_m, char *err,
                                       size_t err_len);

/* Decodes one raw depth packet; returns the ns it took, or -1 with the
 * reason in `err`. */
int64_t pcs_k2_cpu_depth_process(pcs_k2_cpu_depth *processor, const uint8_t *packet,
                                 size_t packet_len, char *err, size_t err_len);

/* Frees a processor; NULL is allowed. */
void pcs_k2_cpu_depth_free(pcs_k2_cpu_depth *processor);

#ifdef __cplusplus
}
#endif

#endif
