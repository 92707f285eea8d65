// The ns-3 scenario of foreco.channel.ns3_backend, compiled at run time by cppyy.
// One call of foreco_ns3::Run builds, runs and destroys one simulation and fills Out.
#include <cstdint>
#include <random>
#include <unordered_map>
#include <vector>

namespace foreco_ns3
{
using namespace ns3;

struct Out
{
    // per frame
    std::vector<int> f_station;
    std::vector<double> f_send;
    std::vector<double> f_done;   // ACK received / dropped (retry limit); -1 while pending
    std::vector<int> f_attempts;
    std::vector<int> f_outcome;   // 0 delivered, 1 retry limit, 2 queue full, 3 pending
    // per attempt (a transmission of a data frame by a station)
    std::vector<int> t_station;
    std::vector<int> t_frame;
    std::vector<double> t_start;
    // what ns-3 did
    uint32_t mpdu_bytes = 0;
    double ppdu_s = 0;
    double slot_s = 0;
    double sifs_s = 0;
    int cw_min = -1;
    int cw_max = -1;
    int aifsn = -1;
    int retry_limit = -1;
    int64_t other_drops = 0;
    // received powers ns-3 computed (dBm; nan: none seen)
    double rx_if_at_ap_dbm = 0.0 / 0.0;
    double rx_if_at_sta_dbm = 0.0 / 0.0;
    double rx_data_at_ap_dbm = 0.0 / 0.0;
    double rx_data_at_sta_dbm = 0.0 / 0.0;
};

struct State
{
    Out* out = nullptr;
    std::vector<Ptr<WifiNetDevice>> devs;
    Address sink;
    std::unordered_map<uint64_t, int> frame_of_uid;
    uint32_t packet_bytes = 0;
    uint32_t queue_size = 10;
    bool forced = true;
    double period = 0.02;
    double stop = 1.0;
    uint32_t cw_min = 15;
    std::mt19937_64 gen;
    Ptr<SpectrumChannel> channel;
    Ptr<WaveformGenerator> jammer;
    Ptr<SpectrumValue> psd;
};

static State g;

static void
OnTx(int st, Ptr<const Packet> p, double)
{
    if (p->GetSize() != g.out->mpdu_bytes)
        return;  // only our data frames (stations send nothing else)
    auto it = g.frame_of_uid.find(p->GetUid());
    if (it == g.frame_of_uid.end())
        return;
    g.out->t_station.push_back(st);
    g.out->t_frame.push_back(it->second);
    g.out->t_start.push_back(Simulator::Now().GetSeconds());
    g.out->f_attempts[it->second] += 1;
}

static void
OnAcked(Ptr<const WifiMpdu> mpdu)
{
    auto it = g.frame_of_uid.find(mpdu->GetPacket()->GetUid());
    if (it == g.frame_of_uid.end())
        return;
    g.out->f_outcome[it->second] = 0;
    g.out->f_done[it->second] = Simulator::Now().GetSeconds();
}

static void
OnDropped(WifiMacDropReason reason, Ptr<const WifiMpdu> mpdu)
{
    auto it = g.frame_of_uid.find(mpdu->GetPacket()->GetUid());
    if (it == g.frame_of_uid.end())
        return;
    if (reason == WIFI_MAC_DROP_REACHED_RETRY_LIMIT)
    {
        g.out->f_outcome[it->second] = 1;
        g.out->f_done[it->second] = Simulator::Now().GetSeconds();
    }
    else
    {
        g.out->f_outcome[it->second] = 2;  // failed enqueue (not expected: checked before)
        g.out->other_drops += 1;
    }
}

static void
OnArrival(bool atAp, Ptr<const SpectrumSignalParameters> signal, uint32_t, double rxDbm, Time)
{
    bool wifi = DynamicCast<const WifiSpectrumSignalParameters>(signal) != nullptr;
    if (atAp)
        (wifi ? g.out->rx_data_at_ap_dbm : g.out->rx_if_at_ap_dbm) = rxDbm;
    else
        (wifi ? g.out->rx_data_at_sta_dbm : g.out->rx_if_at_sta_dbm) = rxDbm;
}

static void
SendFrame(int st)
{
    Ptr<WifiNetDevice> dev = g.devs[st];
    Ptr<Txop> txop = dev->GetMac()->GetTxop();
    Ptr<WifiMacQueue> queue = txop->GetWifiMacQueue();
    int idx = static_cast<int>(g.out->f_station.size());
    g.out->f_station.push_back(st);
    g.out->f_send.push_back(Simulator::Now().GetSeconds());
    g.out->f_done.push_back(-1.0);
    g.out->f_attempts.push_back(0);
    // Q = frames in the MAC queue, the one in service included (ns-3 keeps an MPDU in the
    // queue until it is acknowledged or dropped)
    if (queue->GetNPackets() >= g.queue_size)
    {
        g.out->f_outcome.push_back(2);
    }
    else
    {
        g.out->f_outcome.push_back(3);
        if (g.forced && queue->IsEmpty())
        {
            // the frame becomes head of line: a fresh stage-0 counter, also on an idle medium
            std::uniform_int_distribution<uint32_t> u(0, g.cw_min);
            txop->StartBackoffNow(u(g.gen), 0);
        }
        Ptr<Packet> p = Create<Packet>(g.packet_bytes);
        g.frame_of_uid[p->GetUid()] = idx;
        dev->Send(p, g.sink, 0x88B5);
    }
    double next = Simulator::Now().GetSeconds() + g.period;
    if (next < g.stop)
        Simulator::Schedule(Seconds(g.period), &SendFrame, st);
}

static void
Jam(double duration)
{
    Ptr<SpectrumSignalParameters> params = Create<SpectrumSignalParameters>();
    params->duration = Seconds(duration);
    params->psd = g.psd;
    params->txPhy = g.jammer;
    params->txAntenna = DynamicCast<AntennaModel>(g.jammer->GetAntenna());
    g.channel->StartTx(params);
}

// losses in dB between every pair (all nodes at one point: no path-loss differences among
// stations); powers: 16 dBm Wi-Fi, 0 dBm interferer
int
Run(int n,
    double stop_s,
    double end_s,
    double period_s,
    int queue_size,
    bool forced,
    uint64_t seed,
    uint64_t run,
    uint32_t packet_bytes,
    const std::vector<double>& phases,
    const std::vector<double>& burst_start,
    const std::vector<double>& burst_dur,
    double loss_sta_sta_db,
    double loss_sta_ap_db,
    double loss_if_ap_db,
    double loss_if_sta_db,
    Out& out)
{
    RngSeedManager::SetSeed(static_cast<uint32_t>(seed % 4294967295ULL) + 1);
    RngSeedManager::SetRun(run);
    g = State();
    g.out = &out;
    g.packet_bytes = packet_bytes;
    g.queue_size = static_cast<uint32_t>(queue_size);
    g.forced = forced;
    g.period = period_s;
    g.stop = stop_s;
    g.gen.seed(seed * 1000003ULL + run);

    NodeContainer stas;
    stas.Create(n);
    NodeContainer ap;
    ap.Create(1);
    NodeContainer all(stas, ap);
    NodeContainer jam;
    bool jamming = !burst_start.empty();
    if (jamming)
        jam.Create(1);

    // the channel applies no propagation loss between nodes at one position: stations 1 m
    // from the AP, 1 mm apart (delays of a few ns); the matrix below sets every loss
    MobilityHelper mobility;
    Ptr<ListPositionAllocator> pos = CreateObject<ListPositionAllocator>();
    for (int i = 0; i < n; ++i)
        pos->Add(Vector(1.0 + 1e-3 * i, 0.0, 0.0));
    pos->Add(Vector(0.0, 0.0, 0.0));
    if (jamming)
        pos->Add(Vector(0.0, 1.0, 0.0));
    mobility.SetPositionAllocator(pos);
    mobility.SetMobilityModel("ns3::ConstantPositionMobilityModel");
    mobility.Install(all);
    if (jamming)
        mobility.Install(jam);

    Ptr<MatrixPropagationLossModel> loss = CreateObject<MatrixPropagationLossModel>();
    loss->SetDefaultLoss(loss_sta_sta_db);
    Ptr<MobilityModel> apMob = ap.Get(0)->GetObject<MobilityModel>();
    for (int i = 0; i < n; ++i)
        loss->SetLoss(stas.Get(i)->GetObject<MobilityModel>(), apMob, loss_sta_ap_db, true);
    if (jamming)
    {
        Ptr<MobilityModel> jMob = jam.Get(0)->GetObject<MobilityModel>();
        loss->SetLoss(jMob, apMob, loss_if_ap_db, true);
        for (int i = 0; i < n; ++i)
            loss->SetLoss(jMob, stas.Get(i)->GetObject<MobilityModel>(), loss_if_sta_db, true);
    }
    Ptr<MultiModelSpectrumChannel> channel = CreateObject<MultiModelSpectrumChannel>();
    channel->AddPropagationLossModel(loss);
    channel->SetPropagationDelayModel(CreateObject<ConstantSpeedPropagationDelayModel>());
    g.channel = channel;

    SpectrumWifiPhyHelper phy;
    phy.SetChannel(channel);
    phy.Set("ChannelSettings", StringValue("{1, 20, BAND_2_4GHZ, 0}"));
    phy.Set("TxPowerStart", DoubleValue(16.0));
    phy.Set("TxPowerEnd", DoubleValue(16.0));

    WifiHelper wifi;
    wifi.SetStandard(WIFI_STANDARD_80211g);
    wifi.SetRemoteStationManager("ns3::ConstantRateWifiManager",
                                 "DataMode", StringValue("ErpOfdmRate54Mbps"),
                                 "ControlMode", StringValue("ErpOfdmRate24Mbps"),
                                 "RtsCtsThreshold", UintegerValue(65535),
                                 "FragmentationThreshold", UintegerValue(65535));
    WifiMacHelper mac;
    mac.SetType("ns3::AdhocWifiMac", "QosSupported", BooleanValue(false),
                "FrameRetryLimit", UintegerValue(7));
    NetDeviceContainer devs = wifi.Install(phy, mac, all);
    WifiHelper::AssignStreams(devs, 0);

    for (uint32_t i = 0; i < devs.GetN(); ++i)
    {
        Ptr<WifiNetDevice> dev = DynamicCast<WifiNetDevice>(devs.Get(i));
        Ptr<WifiPhy> p = dev->GetPhy();
        p->SetSlot(MicroSeconds(9));   // ERP short slot (ns-3's 802.11g default is 20 us)
        p->SetSifs(MicroSeconds(10));
        Ptr<Txop> txop = dev->GetMac()->GetTxop();
        txop->SetMinCw(15);
        txop->SetMaxCw(1023);
        txop->SetAifsn(2);
        Ptr<WifiMacQueue> q = txop->GetWifiMacQueue();
        q->SetMaxSize(QueueSize(QueueSizeUnit::PACKETS, static_cast<uint32_t>(queue_size) + 1));
        q->SetAttribute("MaxDelay", TimeValue(Seconds(1e6)));
        if (static_cast<int>(i) < n)
        {
            g.devs.push_back(dev);
            p->TraceConnectWithoutContext("PhyTxBegin", MakeBoundCallback(&OnTx, static_cast<int>(i)));
            dev->GetMac()->TraceConnectWithoutContext("AckedMpdu", MakeCallback(&OnAcked));
            dev->GetMac()->TraceConnectWithoutContext("DroppedMpdu", MakeCallback(&OnDropped));
        }
    }
    g.sink = devs.Get(n)->GetAddress();
    DynamicCast<WifiNetDevice>(devs.Get(n))->GetPhy()->TraceConnectWithoutContext(
        "SignalArrival", MakeBoundCallback(&OnArrival, true));
    g.devs[0]->GetPhy()->TraceConnectWithoutContext("SignalArrival",
                                                    MakeBoundCallback(&OnArrival, false));

    // what ns-3 actually uses
    Ptr<WifiNetDevice> d0 = g.devs[0];
    Ptr<WifiPhy> p0 = d0->GetPhy();
    WifiTxVector txv;
    txv.SetMode(WifiMode("ErpOfdmRate54Mbps"));
    txv.SetPreambleType(WIFI_PREAMBLE_LONG);
    txv.SetChannelWidth(MHz_u{20});
    // MPDU = payload + LLC/SNAP (8) + non-QoS MAC header (24) + FCS (4)
    out.mpdu_bytes = packet_bytes + 8 + 24 + 4;
    out.ppdu_s = WifiPhy::CalculateTxDuration(out.mpdu_bytes, txv, WIFI_PHY_BAND_2_4GHZ).GetSeconds();
    out.slot_s = p0->GetSlot().GetSeconds();
    out.sifs_s = p0->GetSifs().GetSeconds();
    out.cw_min = d0->GetMac()->GetTxop()->GetMinCw(0);
    out.cw_max = d0->GetMac()->GetTxop()->GetMaxCw(0);
    out.aifsn = d0->GetMac()->GetTxop()->GetAifsn(0);
    out.retry_limit = d0->GetMac()->GetFrameRetryLimit();
    g.cw_min = static_cast<uint32_t>(out.cw_min);

    if (jamming)
    {
        // a non-802.11 signal over the 20 MHz of channel 1, 0 dBm in all
        Bands bands;
        BandInfo b;
        b.fc = 2412e6;
        b.fl = 2402e6;
        b.fh = 2422e6;
        bands.push_back(b);
        Ptr<SpectrumModel> model = Create<SpectrumModel>(bands);
        g.psd = Create<SpectrumValue>(model);
        *g.psd = 1e-3 / 20e6;
        WaveformGeneratorHelper wgh;
        wgh.SetChannel(channel);
        wgh.SetTxPowerSpectralDensity(g.psd);
        NetDeviceContainer jd = wgh.Install(jam);
        g.jammer = DynamicCast<WaveformGenerator>(
            DynamicCast<NonCommunicatingNetDevice>(jd.Get(0))->GetPhy());
        // without a mobility model the channel applies no propagation loss to the signal
        g.jammer->SetMobility(jam.Get(0)->GetObject<MobilityModel>());
        for (size_t k = 0; k < burst_start.size(); ++k)
            Simulator::Schedule(Seconds(burst_start[k]), &Jam, burst_dur[k]);
    }

    for (int i = 0; i < n; ++i)
        Simulator::Schedule(Seconds(phases[i]), &SendFrame, i);
    Simulator::Stop(Seconds(end_s));
    Simulator::Run();
    Simulator::Destroy();
    g = State();
    return 0;
}
} // namespace foreco_ns3
