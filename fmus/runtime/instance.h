/*
 * instance.h -- the version-neutral core of the shared FMI 2.0 / 3.0 co-simulation runtime.
 *
 * fmi2Functions.c and fmi3Functions.c are thin wrappers: they translate the FMI calling
 * conventions (types, callbacks, status codes) and delegate everything else -- the mode
 * state machine, value-reference lookup, type/causality/variability checks, range
 * validation, lazy output updates, FMU state handling and logging -- to instance.c.
 * Models never include this header; they use model.h only.
 */
#ifndef FLX_INSTANCE_H
#define FLX_INSTANCE_H

#include "model.h"
#include "variable_table.h"

/* Status codes: identical numbering to fmi2Status / fmi3Status and ModelStatus. */
typedef enum {
    FLX_OK = 0,
    FLX_WARNING = 1,
    FLX_DISCARD = 2,
    FLX_ERROR = 3,
    FLX_FATAL = 4
} FlxStatus;

/* Modes of the state machines (bit flags so allowed sets are masks): co-simulation
 * Instantiated -> Initialization -> Step -> Terminated; model exchange Instantiated ->
 * Initialization -> Event <-> ContinuousTime -> Terminated; FMI 3 Configuration from
 * Instantiated (structural parameters). */
typedef enum {
    FLX_MODE_INSTANTIATED = 1 << 0,
    FLX_MODE_INITIALIZATION = 1 << 1,
    FLX_MODE_STEP = 1 << 2,
    FLX_MODE_TERMINATED = 1 << 3,
    FLX_MODE_ERROR = 1 << 4,
    FLX_MODE_FATAL = 1 << 5,
    FLX_MODE_EVENT = 1 << 6,
    FLX_MODE_CONTINUOUS_TIME = 1 << 7,
    FLX_MODE_CONFIGURATION = 1 << 8
} FlxMode;

/* The interface an instance was created for. */
typedef enum { FLX_CO_SIMULATION_INSTANCE = 0, FLX_MODEL_EXCHANGE_INSTANCE = 1 } FlxInterface;

/* Modes in which values may be read. */
#define FLX_MODES_GET                                                                              \
    (FLX_MODE_INITIALIZATION | FLX_MODE_STEP | FLX_MODE_EVENT | FLX_MODE_CONTINUOUS_TIME |       \
     FLX_MODE_TERMINATED | FLX_MODE_ERROR)

/* Log categories (bit flags), names as listed in the modelDescription.xml. */
enum {
    FLX_LOG_EVENTS = 1 << 0,
    FLX_LOG_WARNING = 1 << 1,
    FLX_LOG_DISCARD = 1 << 2,
    FLX_LOG_ERROR = 1 << 3,
    FLX_LOG_FATAL = 1 << 4,
    FLX_LOG_ALL_CATEGORIES = (1 << 5) - 1
};

/* Delivers one finished log message to the master (implemented by each FMI wrapper). */
typedef void (*FlxLogSink)(ModelInstance *inst, FlxStatus status, const char *category,
                           const char *message);

struct ModelInstance {
    ModelData data;          /* the FMU state proper (copied by get/set FMU state) */
    ModelData step_backup;   /* data before the running call: restored when it fails */
    int fmi_version;         /* 2 or 3 */
    FlxInterface interface;  /* co-simulation or model exchange */
    FlxMode mode;
    char *instance_name;
    char *resource_dir;      /* local path of the resources folder, "" if unknown */
    FlxLogSink log_sink;
    void *wrapper_context;   /* owned by the FMI wrapper (callbacks), freed by it */
    bool logging_on;
    unsigned log_categories;
    double start_time;
    bool stop_time_defined;
    double stop_time;
    void *model_resources;   /* flx_model_resources() slot */
    char message[2048];      /* scratch buffer for formatting log messages */
    char reason[512];        /* reason given by flx_discard() in the running model call */
    char terminate_reason[512]; /* reason given by flx_request_terminate() */
    void *call_argument;     /* argument of the running model call (model_event_update) */
    uint64_t config_u64[FLX_STORAGE(N_UINT64)]; /* structural parameters when entering Configuration */
};

/* ---- lifecycle ------------------------------------------------------------------- */
ModelInstance *flx_instantiate(int fmi_version, FlxInterface interface, const char *instance_name,
                               const char *token, const char *resource_dir, bool logging_on,
                               FlxLogSink sink, void *wrapper_context);
void flx_free_instance(ModelInstance *inst);
/* Remove ``inst`` from this library's live instances; false when it is not one (freed already, or
 * not ours): the FMI wrappers then ignore the free instead of freeing twice. */
bool flx_untrack_instance(ModelInstance *inst);
FlxStatus flx_set_debug_logging(ModelInstance *inst, const char *function, bool logging_on,
                                size_t n_categories, const char *const categories[]);
FlxStatus flx_enter_initialization(ModelInstance *inst, const char *function, double start_time,
                                   bool stop_time_defined, double stop_time);
FlxStatus flx_exit_initialization(ModelInstance *inst, const char *function);
FlxStatus flx_terminate(ModelInstance *inst, const char *function);
FlxStatus flx_reset(ModelInstance *inst, const char *function);
FlxStatus flx_do_step(ModelInstance *inst, const char *function, double current_point,
                      double step_size);

/* ---- values ------------------------------------------------------------------------- */
/* Get/set by value reference with the FMI 3 nValues semantics: `values` is an array of the C
 * type of `type` (double, float, int8_t ... int64_t, bool, const char *) holding n_values
 * elements, arrays row-major. FLX_INT32 also reaches Enumeration variables in FMI 2, FLX_INT64
 * in FMI 3. */
FlxStatus flx_get_values(ModelInstance *inst, const char *function, FlxType type,
                         const uint32_t vr[], size_t nvr, void *values, size_t n_values);
FlxStatus flx_set_values(ModelInstance *inst, const char *function, FlxType type,
                         const uint32_t vr[], size_t nvr, const void *values, size_t n_values);
/* The scalar shorthands of the FMI 2 wrapper (n values for n value references). */
FlxStatus flx_get_float64(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, double values[]);
FlxStatus flx_set_float64(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, const double values[]);
FlxStatus flx_get_int32(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                        int32_t values[]);
FlxStatus flx_set_int32(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                        const int32_t values[]);
FlxStatus flx_get_boolean(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, bool values[]);
FlxStatus flx_set_boolean(ModelInstance *inst, const char *function, const uint32_t vr[],
                          size_t n, const bool values[]);
FlxStatus flx_get_string(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                         const char *values[]);
FlxStatus flx_set_string(ModelInstance *inst, const char *function, const uint32_t vr[], size_t n,
                         const char *const values[]);

/* ---- FMI 3 only (values_fmi3.c): Binary values, configuration mode -------------------- */
FlxStatus flx_get_binary(ModelInstance *inst, const char *function, const uint32_t vr[], size_t nvr,
                         size_t sizes[], const uint8_t *values[], size_t n_values);
FlxStatus flx_set_binary(ModelInstance *inst, const char *function, const uint32_t vr[], size_t nvr,
                         const size_t sizes[], const uint8_t *const values[], size_t n_values);
FlxStatus flx_enter_configuration(ModelInstance *inst, const char *function);
FlxStatus flx_exit_configuration(ModelInstance *inst, const char *function);

/* ---- model exchange (model_exchange.c; only with FLX_MODEL_EXCHANGE) -------------------- */
#ifdef FLX_MODEL_EXCHANGE
/* What fmi2NewDiscreteStates / fmi3UpdateDiscreteStates report. */
typedef struct {
    bool new_discrete_states_needed;
    bool terminate_simulation;
    bool nominals_changed;
    bool values_changed;
    bool next_event_time_defined;
    double next_event_time;
} FlxEventInfo;
FlxStatus flx_me_enter_event_mode(ModelInstance *inst, const char *function);
FlxStatus flx_me_update_discrete_states(ModelInstance *inst, const char *function, FlxEventInfo *info);
FlxStatus flx_me_enter_continuous_time_mode(ModelInstance *inst, const char *function);
FlxStatus flx_me_completed_integrator_step(ModelInstance *inst, const char *function,
                                           bool *enter_event_mode, bool *terminate_simulation);
FlxStatus flx_me_set_time(ModelInstance *inst, const char *function, double time);
FlxStatus flx_me_set_states(ModelInstance *inst, const char *function, const double x[], size_t nx);
FlxStatus flx_me_get_states(ModelInstance *inst, const char *function, double x[], size_t nx);
FlxStatus flx_me_get_derivatives(ModelInstance *inst, const char *function, double dx[], size_t nx);
FlxStatus flx_me_get_event_indicators(ModelInstance *inst, const char *function, double z[], size_t nz);
FlxStatus flx_me_get_nominals(ModelInstance *inst, const char *function, double nominals[], size_t nx);
size_t flx_me_number_of_states(const ModelInstance *inst);
size_t flx_me_number_of_event_indicators(const ModelInstance *inst);
/* Model functions as the runtime runs them in model exchange (outputs, derivatives, event
 * indicators; model_initialize first in initialization). */
ModelStatus flx_me_initialize(ModelInstance *inst);
ModelStatus flx_me_evaluate(ModelInstance *inst);
#endif

/* ---- FMU state ----------------------------------------------------------------------- */
FlxStatus flx_get_fmu_state(ModelInstance *inst, const char *function, void **state);
FlxStatus flx_set_fmu_state(ModelInstance *inst, const char *function, const void *state);
FlxStatus flx_free_fmu_state(ModelInstance *inst, const char *function, void **state);
size_t flx_serialized_state_size(void);
FlxStatus flx_serialize_fmu_state(ModelInstance *inst, const char *function, const void *state,
                                  unsigned char *buffer, size_t size);
FlxStatus flx_deserialize_fmu_state(ModelInstance *inst, const char *function,
                                    const unsigned char *buffer, size_t size, void **state);

/* ---- helpers for the wrappers --------------------------------------------------------- */
/* Check that `function` may be called in the current mode (mask of FlxMode). Logs and moves to
 * the error state when not. */
bool flx_allowed(ModelInstance *inst, const char *function, unsigned mode_mask);
/* Log an error, move to the error state and return FLX_ERROR. */
FlxStatus flx_fail(ModelInstance *inst, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;
/* "function is not supported by <Model> (...)": logs, error state, FLX_ERROR. */
FlxStatus flx_unsupported(ModelInstance *inst, const char *function, const char *reason);
/* Human-readable name of a mode, for messages. */
const char *flx_mode_name(FlxMode mode);

/* ---- internal: shared by instance.c and values.c ------------------------------------------ */
/* Run a model function with backup/restore of the data on failure or non-finite results. */
FlxStatus flx_run_model(ModelInstance *inst, const char *function, ModelStatus (*fn)(ModelInstance *));
/* Check that the model left no non-finite Float64 value in the storage. */
FlxStatus flx_check_model_values(ModelInstance *inst, const char *function);
/* Bring stale outputs up to date (update_outputs in step mode, initialize in init mode; in
 * model exchange also the derivatives and event indicators). */
FlxStatus flx_refresh_outputs(ModelInstance *inst, const char *function);
/* Number of elements of a variable at the current dimensions (1 for scalars). */
size_t flx_element_count(const ModelData *data, const FlxVariable *v);
/* The variable of value reference vr, or NULL. */
const FlxVariable *flx_find_variable(uint32_t vr);
/* May v be set in the current mode (causality, variability, interface)? Logs and fails if not. */
bool flx_settable(ModelInstance *inst, const char *function, const FlxVariable *v);
/* Check one Float64 value for variable v (finite, in range); logs and fails otherwise. */
bool flx_check_float64(ModelInstance *inst, const char *function, const FlxVariable *v, size_t element,
                       double x);
/* Log under the category of status (logEvents for FLX_OK) when enabled; errors always. */
void flx_log_status(ModelInstance *inst, FlxStatus status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

#endif /* FLX_INSTANCE_H */
